#!/usr/bin/env bash
# One device call of measurements (docs/performance.md): the planar engine's throughput in both
# layouts side by side with MJX, its loop-body kernel count, the scan unroll and command buffers,
# and a cold then warm `study-run-speed`, each writing under $OUT. Usage: bash benchmarks/gpu_session.sh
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
# The scan unrolled, and command buffers off (the default puts the loop body's fusions in CUDA
# graphs) against all of WHILE and CONDITIONAL in them: launch overhead at a study's 610 worlds.
$py benchmarks/throughput.py --engines planar --batches 610 32768 --seconds 1 --unroll 4 8 \
  --no-baselines --out "$out/throughput.md" > "$out/unroll.log" 2>&1
for cb in "" "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"; do
  XLA_FLAGS="--xla_gpu_enable_command_buffer=$cb" $py benchmarks/throughput.py --engines planar \
    --batches 610 --seconds 1 --no-baselines --label "command buffers: ${cb:-none}" \
    --out "$out/throughput.md" >> "$out/command_buffers.log" 2>&1
done
for pass in cold warm; do
  s0=$(date +%s.%N)
  $py -m biped_opt.study studies/run_speed.toml --out "/tmp/study_$pass" --fresh \
    > "$out/study_$pass.log" 2>&1
  echo "$pass $($py -c "print(round($(date +%s.%N) - $s0, 2))") s" >> "$out/study_times.txt"
  cp "/tmp/study_$pass/run_log.json" "$out/study_${pass}_run_log.json" 2>/dev/null
done
