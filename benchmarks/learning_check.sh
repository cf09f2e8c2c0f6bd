#!/usr/bin/env bash
# The batched engine's learning check (docs/results/plan_learning_check.yaml), resumable:
# rerun the same command and every variant continues from its last snapshot.
#   bash benchmarks/learning_check.sh [VARIANT ...]   (default: all; sb3 batched-fp32 batched-fp32-pf2)
#   SEEDS=0,1,2,3,4 WORKERS=1 bash benchmarks/learning_check.sh sb3
# Then: python benchmarks/learning_check.py
set -euo pipefail
ROOT=${LEARNING_CHECK_ROOT:-$HOME/.cache/confounded-envs/learning_check}
SEEDS=${SEEDS:-0,1,2,3,4}
WORKERS=${WORKERS:-1}
common=(--env ConfoundedHopper-v5-mask2 --shaping full --seeds "$SEEDS" --steps 100000
        --eval-every 4000 --eval-episodes 10)
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(sb3 batched-fp32 batched-fp32-pf2)
for v in "${variants[@]}"; do
  case $v in
    sb3) extra=(--engine sb3 --workers "$WORKERS" --snapshot-every 25000) ;;
    batched-fp32) extra=(--engine batched --precision fp32 --policy-frequency 1 --snapshot-every 10000) ;;
    batched-fp32-pf2) extra=(--engine batched --precision fp32 --policy-frequency 2 --snapshot-every 10000) ;;
    *) echo "unknown variant $v; choose from sb3 batched-fp32 batched-fp32-pf2" >&2; exit 2 ;;
  esac
  python -m confounded_envs.benchmark run "${common[@]}" "${extra[@]}" --out "$ROOT/$v"
done
