#!/usr/bin/env bash
# Regenerate the GPU tables of docs/performance.md on this machine's GPU.
#
#   bash benchmarks/gpu_figures.sh OUT
#
# Writes, under OUT:
#   device.txt            the GPU (nvidia-smi) and JAX's version and devices
#   benchmarks.md         throughput sweep: MJX steps/s against batch size, the dense
#                         factorisation side by side, MuJoCo's C engine (benchmarks/throughput.py)
#   timings.csv           step,rc,wall_s: both Fig. 7 studies, cold (empty compilation cache) and
#                         warm (compilation cache and exported rollouts from the cold run)
#   studies/<name>/       the studies' tables and figures (run_speed, walk_speed; -warm: the
#                         second run)
#   log.txt               everything the commands printed
#
# Needs the package installed with JAX's CUDA build (`make install` on a machine with an NVIDIA
# GPU). PY selects the interpreter (default .venv/bin/python when it exists, else python3). The
# compilation cache used for the cold/warm pair lives in OUT/cache and is removed at the end, so
# the user's own cache (.cache/jax) is neither used nor touched. About 10 minutes on one
# NVIDIA H100 80GB.
set -u
out=${1:?usage: bash benchmarks/gpu_figures.sh OUT}
mkdir -p "$out"
out=$(cd "$out" && pwd)
log=$out/log.txt
if [ -z "${PY:-}" ]; then
  if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
export PYTHONUNBUFFERED=1 BIPED_OPT_NO_PROGRESS=1 BIPED_OPT_CACHE=$out/cache

{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
  $PY -c "import jax; print('jax', jax.__version__, jax.devices())"; } >"$out/device.txt" 2>&1
cat "$out/device.txt"
$PY -c "import jax, sys; sys.exit(jax.default_backend() != 'gpu')" ||
  { echo "JAX sees no GPU (see $out/device.txt)" >&2; exit 2; }

echo "step,rc,wall_s" >"$out/timings.csv"
timed() {  # timed LABEL CMD...: one command's wall time, appended to timings.csv
  local label=$1; shift
  local t0 t1 rc
  t0=$(date +%s.%N)
  "$@" >>"$log" 2>&1; rc=$?
  t1=$(date +%s.%N)
  echo "$label,$rc,$(awk "BEGIN{printf \"%.1f\", $t1 - $t0}")" | tee -a "$out/timings.csv"
}

# Throughput against batch size; the dense factorisation (the default before 2026-12-14) in the
# same run, and MuJoCo's C engine on all cores.
timed "throughput" $PY benchmarks/throughput.py --batches 610 16384 32768 65536 131072 \
  --seconds 1 --variants dense --out "$out/benchmarks.md"

# The two Fig. 7 studies, whole command, process start to files written: cold, then warm.
rm -rf "$BIPED_OPT_CACHE"
for s in run_speed walk_speed; do
  timed "$s cold cache" $PY -m biped_opt.study studies/$s.toml --out "$out/studies/$s"
  timed "$s warm cache" $PY -m biped_opt.study studies/$s.toml --out "$out/studies/$s-warm"
done

rm -rf "$BIPED_OPT_CACHE" "$out"/studies/*/checkpoint
echo "tables in $out: benchmarks.md, timings.csv, studies/"
