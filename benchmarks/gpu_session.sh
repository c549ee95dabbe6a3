#!/usr/bin/env bash
# One device call of measurements (benchmarks/README or docs/performance.md): the planar
# engine's throughput in both layouts side by side with MJX, its loop-body kernel count, and a
# cold then warm `study-run-speed`, each writing under $OUT. Usage: bash benchmarks/gpu_session.sh
set -u
out=${OUT:-/tmp/gpu_session}
mkdir -p "$out"
py=${PY:-python3}
export BIPED_OPT_CACHE=${BIPED_OPT_CACHE:-/tmp/jax_cache}  # the warm pass reads the cold's compiles
nvidia-smi -L > "$out/device.txt" 2>&1
{
  $py benchmarks/hlo_kernels.py --batch 610 --engine planar --out "$out/kernels.md"
  $py benchmarks/hlo_kernels.py --batch 610 --engine planar --layout fenced --out "$out/kernels.md"
  $py benchmarks/hlo_kernels.py --batch 610 --engine mjx --out "$out/kernels.md"
} > "$out/kernels.log" 2>&1
$py benchmarks/throughput.py --engines planar mjx --batches 610 32768 131072 \
  --seconds 2 --rounds 1 --variants fenced --c-batch 256 --out "$out/throughput.md" \
  > "$out/throughput.log" 2>&1
for pass in cold warm; do
  s0=$(date +%s.%N)
  $py -m biped_opt.study studies/run_speed.toml --out "/tmp/study_$pass" --fresh \
    > "$out/study_$pass.log" 2>&1
  echo "$pass $($py -c "print(round($(date +%s.%N) - $s0, 2))") s" >> "$out/study_times.txt"
  cp "/tmp/study_$pass/run_log.json" "$out/study_${pass}_run_log.json" 2>/dev/null
done
