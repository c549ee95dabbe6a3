#!/usr/bin/env bash
# Regenerate every committed CPU-side result after a change to the simulator's numerics, in
# dependency order; the GPU-made ones come from `bash benchmarks/gpu_regen.sh OUT`.
#
#   bash benchmarks/regen_cpu.sh base     # presets, the six CPU studies, stability, searches, method comparison
#   bash benchmarks/regen_cpu.sh maps     # the two B-w maps on the CPU (about 11 min each) on a machine without a GPU
#   bash benchmarks/regen_cpu.sh front    # after a new results/pareto: one body, the front's multipliers, the report
#
# Each step's wall time goes to results/regen_cpu_timings.csv (not committed) and its output to
# /tmp/regen_cpu.log. Old checkpoints are removed first: a regeneration never resumes.
set -u
phase=${1:?phase: base, maps or front}
py=.venv/bin/python
log=${REGEN_LOG:-/tmp/regen_cpu.log}
times=results/regen_cpu_timings.csv
[ -f "$times" ] || echo "step,rc,wall_s" >"$times"
timed() {  # timed LABEL CMD...
  local label=$1; shift
  local t0=$(date +%s.%N) rc
  echo "== $label: $*" >>"$log"
  "$@" >>"$log" 2>&1; rc=$?
  echo "$label,$rc,$(awk "BEGIN{printf \"%.1f\", $(date +%s.%N) - $t0}")" | tee -a "$times"
}
export BIPED_OPT_NO_PROGRESS=1
case $phase in
base)
  make install >>"$log" 2>&1
  find results/studies results/search results/stability -name checkpoint -type d -prune -exec rm -rf {} +
  timed simulate-walk make simulate-walk
  timed simulate-run make simulate-run
  for s in walk-speed run-speed walk-amplitude run-amplitude walk-frequency run-frequency; do
    timed "$s" make "study-$s"
  done
  timed stability make stability
  timed searches make searches
  ;;
maps)
  for s in walk-map run-map; do
    timed "$s" make "study-$s"
  done
  ;;
front)
  # The front's multipliers first: the one-body search is seeded from its Floquet-stable members.
  timed recheck-front $py benchmarks/recheck_front.py results/pareto --floquet
  timed one-body make study-one-body
  timed report make report
  ;;
*) echo "unknown phase '$phase' (base, maps or front)" >&2; exit 2 ;;
esac
