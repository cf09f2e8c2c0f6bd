#!/usr/bin/env bash
# Issue 21, item 4: remake the 12 SAC level datasets (v1) by registry.yaml's recipes:
# each task's behaviour SAC trains until the mean of its last 10 training returns reaches
# each level's target (datasets: in registry.yaml), recording each level at that point.
# Resumable: rerun the same command; a finished task's datasets are kept, a killed one
# continues from its last checkpoint (~/.cache/confounded-envs/collect/<task>-v1/).
#   bash benchmarks/remake_datasets.sh          # both lanes, one core each
#   bash benchmarks/remake_datasets.sh a        # lane a only: Hopper, then Ant
#   bash benchmarks/remake_datasets.sh b        # lane b only: Walker2d, then HalfCheetah
# Then, once all four are done, the committed samples (tests/data/<task>_sample_v1.npz,
# seeded, so remade identically from the same datasets; the refits' phi_mean and
# informativeness are measured on them), and the table in docs/datasets.md too:
#   bash benchmarks/remake_datasets.sh samples
#   bash benchmarks/remake_datasets.sh finish      # the table, then the samples
# (the campaign driver runs `samples` only: the table in docs/datasets.md is the
# session's to write and commit, with `finish`)
# Logs: $LOGS/<task>.log (default ~/.cache/confounded-envs/remake). A task that stops at
# its step cap ("did not reach its target") continues with a larger cap, e.g.
#   STEPS_Ant=900000 bash benchmarks/remake_datasets.sh a
set -euo pipefail
cd "$(dirname "$0")/.."   # finish writes docs/datasets.md and tests/data/ of this checkout
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
LOGS=${REMAKE_LOGS:-$HOME/.cache/confounded-envs/remake}
mkdir -p "$LOGS"
# Hopper and Walker2d first: the item 5 refits start with their causal potentials. The
# lanes' step caps are 1M and 1.1M (Hopper 300k + Ant 700k; Walker2d 700k +
# HalfCheetah 400k), so that neither core waits long for the other. Walker2d's and
# Ant's caps leave room: their targets are judged on stochastic training returns, and
# Ant often stalls near 1,000 for a while; a cap costs nothing once a target is met.
# A task that fails (e.g. its cap reached before its target) does not stop its lane: the
# next task runs, so the core stays busy; the lane fails at its end.
lane() { local rc=0; for t in "$@"; do
  local cap="STEPS_${t%%-*}" extra=()
  [ -n "${!cap:-}" ] && extra=(--steps "${!cap}")
  echo "=== $t $(date -u +%FT%TZ) ${extra[*]}" >> "$LOGS/$t.log"
  python -m potentials.collect --task "$t" --threads 1 --no-progress "${extra[@]}" \
    >> "$LOGS/$t.log" 2>&1 || { rc=$?; echo "=== $t FAILED (exit $rc)" >> "$LOGS/$t.log"; }
done; return $rc; }
case ${1:-both} in
  a) lane Hopper-v5 Ant-v5 ;;
  b) lane Walker2d-v5 HalfCheetah-v5 ;;
  both) lane Hopper-v5 Ant-v5 & a=$!; lane Walker2d-v5 HalfCheetah-v5 & b=$!
        rc=0; wait $a || rc=$?; wait $b || rc=$?; exit $rc ;;  # both end; either fails it
  samples|finish)
    [ "$1" = finish ] && python -m potentials.collect --report --doc docs/datasets.md
    for t in Hopper-v5 HalfCheetah-v5 Walker2d-v5 Ant-v5; do
      # Ant's 105 dims: 2000 rows, as its v0 sample, keep the committed file near 270 KB
      python scripts/make_test_sample.py --task "$t" --n "$([ "$t" = Ant-v5 ] && echo 2000 || echo 5000)"
    done ;;
  *) echo "give a, b, both, samples or finish" >&2; exit 2 ;;
esac
