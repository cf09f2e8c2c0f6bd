#!/usr/bin/env bash
# Recurrent SAC on Hopper-mask2 (docs/results/plan_recurrent_hopper_mask2.yaml; exploratory),
# into the evidence run's results tree, resumable: rerun the same command.
#   bash benchmarks/recurrent_hopper_mask2.sh
#   WORKERS=1 bash benchmarks/recurrent_hopper_mask2.sh   # one core (the same runs, in turn)
# Then: python -m confounded_envs.benchmark summarize "$ROOT" \
#           --plan docs/results/plan_recurrent_hopper_mask2.yaml
set -euo pipefail
ROOT=${HOPPER_MASK2_ROOT:-$HOME/.cache/confounded-envs/hopper_mask2}
python -m confounded_envs.benchmark run --env ConfoundedHopper-v5-mask2 --methods recurrent \
  --seeds 3 --steps 80000 --eval-every 4000 --eval-episodes 10 --snapshot-every 10000 \
  --seq-batch 16 --seq-len 50 --out "$ROOT" --workers "${WORKERS:-2}" --seeds-per-process 2
