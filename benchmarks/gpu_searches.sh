#!/usr/bin/env bash
# The README's two searches at the GPU's default budget (2,000 candidates), side by side on one
# GPU (a search's 10-friction generations are latency-bound there, so two processes overlap),
# with a population of 64 (about the cost of CMA-ES's default 12 on a latency-bound GPU: 640
# worlds a generation instead of 160). Writes $OUT/searches.tgz (results/search/<name>-gpu) and
# the logs. Usage: OUT=dir bash benchmarks/gpu_searches.sh
set -u
out=${OUT:-/tmp/gpu_searches}
mkdir -p "$out" /tmp/gs
py=${PY:-python3}
nvidia-smi -L > "$out/device.txt" 2>&1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.4 BIPED_OPT_CACHE=/tmp/jax_cache
s=(--out /tmp/gs/search --fresh --popsize 64)
t0=$(date +%s)
timeout ${LIMIT:-480} $py -m biped_opt.search --objective stability --gait run "${s[@]}" \
  --name stability-run-gpu > "$out/stability.log" 2>&1 &
timeout ${LIMIT:-480} $py -m biped_opt.search --objective speed --gait walk "${s[@]}" \
  --name speed-walk-gpu > "$out/speed.log" 2>&1 &
wait
echo "both searches: $(( $(date +%s) - t0 )) s" > "$out/times.txt"
tar czf "$out/searches.tgz" -C /tmp/gs search
