#!/usr/bin/env bash
# The pre-registered Hopper-mask2 run (docs/results/plan_hopper_mask2.yaml), resumable:
# rerun the same command and every run continues from its last snapshot.
#   bash benchmarks/hopper_mask2.sh 1          # stage 1 (all arms)
#   bash benchmarks/hopper_mask2.sh 2          # stage 2 (none, causal to 20 seeds), only
#                                              #   if `summarize --plan` says "continue"
#   ENGINE=sb3 bash benchmarks/hopper_mask2.sh 1   # the plan's contingency (check failed)
# Two processes, one a core, one seed a process (a snapshot every 10,000 steps). One seed a
# process, not 5: a seed's run is bit-identical alone or among others
# (tests/confounded_envs/test_batched_engine.py), N = 1 gives about 0.9x N = 5's
# seed-steps/s (docs/results/sac_throughput_full.md: 54.1 against 60.4), and a 300k run
# then takes about 2.5 h, one session, where 5 seeds took about 10 h over 3-4 sessions:
# a machine handed back without its cache (2026-12-25) loses at most one session's runs.
# Then: python -m confounded_envs.benchmark summarize "$ROOT" --plan docs/results/plan_hopper_mask2.yaml
set -euo pipefail
STAGE=${1:?give the stage: 1 or 2}
ROOT=${HOPPER_MASK2_ROOT:-$HOME/.cache/confounded-envs/hopper_mask2}
ENGINE=${ENGINE:-batched}
ENV=ConfoundedHopper-v5-mask2
common=(--env "$ENV" --steps 300000 --eval-every 4000 --eval-episodes 10 --snapshot-every 10000
        --out "$ROOT" --workers 2 --seeds-per-process 1)
if [ "$ENGINE" = batched ]; then
  common+=(--engine batched --precision fp32 --policy-frequency 2)
  few=5
else
  common+=(--engine sb3)
  few=3
fi
run() { python -m confounded_envs.benchmark run "${common[@]}" "$@"; }
# A machine handed back without its cache: the finished seeds committed in the repo go
# back into the default root (so they are skipped, not run again), and no new seed starts
# under other library versions than the committed ones (a fresh pip picked mujoco 4.2.0).
REPO=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${HOPPER_MASK2_ROOT:-}" ]; then
  python "$REPO/benchmarks/copy_finished_logs.py" --restore "$REPO/docs/results/runs" "$ROOT"
fi
python "$REPO/benchmarks/check_run_versions.py" "$REPO/docs/results/runs"
case $STAGE in
  1)
    run --shaping none,causal,constant --seeds 10
    run --shaping causal-invariant,full --seeds "$few"
    ;;
  2)
    run --shaping none,causal --seeds 20
    ;;
  *) echo "stage must be 1 or 2" >&2; exit 2 ;;
esac
