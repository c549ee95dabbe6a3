#!/usr/bin/env bash
# Regenerate every committed result (all are made on the CPU, docs/results.md) through its make
# target, in dependency order; tests/docs/test_benchmarks.py checks that every make target
# docs/results.md names for a committed result is run here.
#
#   bash benchmarks/regen_cpu.sh base       # presets, six studies, stability, searches, robustness, method comparison
#   bash benchmarks/regen_cpu.sh maps       # the two B-w maps (about 3 min each on the CPU kernel), then the report
#   bash benchmarks/regen_cpu.sh front      # the Pareto map, its front's multipliers, the one body seeded from it
#   bash benchmarks/regen_cpu.sh calibrate  # the identification (20-47 min), then the adoption checks
#   bash benchmarks/regen_cpu.sh all        # the four in this order
#
# Each step's wall time goes to results/regen_cpu_timings.csv (not committed) and its output to
# /tmp/regen_cpu.log. Old checkpoints are removed first: a regeneration never resumes.
set -u
phase=${1:?phase: base, maps, front, calibrate or all}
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
run_phase() {
  find results -name checkpoint -type d -prune -exec rm -rf {} +
  case $1 in
  base)
    timed simulate-walk make simulate-walk
    timed simulate-run make simulate-run
    for s in walk-speed run-speed walk-speed-40 run-speed-40 walk-amplitude run-amplitude walk-frequency run-frequency; do
      timed "$s" make "study-$s"
    done
    timed stability make stability
    timed stability-i2 make stability-i2
    timed searches make searches
    # The Fig. 7 studies' fall bands come from results/studies.
    timed robustness make robustness
    timed robustness-r6 make robustness-r6
    timed compare-methods make compare-methods
    ;;
  maps)
    for s in walk-map run-map; do
      timed "$s" make "study-$s"
    done
    timed report make report
    ;;
  front)
    # The front's multipliers first: the one-body search is seeded from its Floquet-stable members.
    timed pareto make pareto
    timed pareto-recheck make pareto-recheck
    timed one-body make study-one-body
    ;;
  calibrate)
    timed calibrate make calibrate
    timed adoption make adoption
    timed adoption-i1 make adoption-i1
    ;;
  *) echo "unknown phase '$1' (base, maps, front, calibrate or all)" >&2; exit 2 ;;
  esac
}
make install >>"$log" 2>&1
if [ "$phase" = all ]; then
  for p in base maps front calibrate; do run_phase "$p"; done
else
  run_phase "$phase"
fi
