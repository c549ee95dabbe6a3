#!/usr/bin/env bash
# Is a GPU study bitwise reproducible run to run? Two runs of studies/run_speed.toml with XLA's
# deterministic-ops flag, compared world by world, and the throughput cost of the flag.
#   bash benchmarks/gpu_determinism.sh OUTDIR
set -u
out=${1:?output directory}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 BIPED_OPT_NO_PROGRESS=1 BIPED_OPT_CACHE=/tmp/det_cache
det="--xla_gpu_deterministic_ops=true"
for i in 1 2; do
  XLA_FLAGS=$det python3 -m biped_opt.study studies/run_speed.toml --out /tmp/det$i >>"$out/log.txt" 2>&1
done
python3 - "$out" <<'PY' >>"$out/log.txt" 2>&1
import sys, pandas as pd
a, b = (pd.read_parquet(f"/tmp/det{i}/table.parquet") for i in (1, 2))
print(f"deterministic ops: bitwise-equal speeds {(a.speed == b.speed).mean():.4f}, same gait {(a.gait == b.gait).mean():.4f}")
PY
XLA_FLAGS=$det python3 benchmarks/throughput.py --batches 32768 --seconds 1 --no-baselines \
  --label "with XLA_FLAGS=$det" --out "$out/benchmarks.md" >>"$out/log.txt" 2>&1
grep -v -i warn "$out/log.txt" | tail -30
