#!/usr/bin/env bash
# Issue 22, item 4: full-state SAC reference runs at the evidence plan's budget and eval
# settings (300k steps, eval every 4,000 with 10 episodes; batched fp32, actor every 2nd
# step, as the evidence run's `full` arm), 3 seeds a task, one process (one core) a task.
# Resumable: rerun the same command. Hopper's reference comes from the evidence run.
#   bash benchmarks/reference_runs.sh Walker2d-v5 Ant-v5
# Then, for each task: python benchmarks/reference_scores.py sac "$ROOT" --task T --write
set -euo pipefail
ROOT=${REFS_ROOT:-$HOME/.cache/confounded-envs/refs}
for task in "${@:?give base tasks, e.g. Walker2d-v5 HalfCheetah-v5 Ant-v5}"; do
  python -m confounded_envs.benchmark run --env "$task" --shaping full --seeds 3 \
    --steps 300000 --eval-every 4000 --eval-episodes 10 --snapshot-every 10000 \
    --engine batched --precision fp32 --policy-frequency 2 \
    --out "$ROOT" --workers 1 --seeds-per-process 3
done
