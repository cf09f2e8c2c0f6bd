#!/usr/bin/env bash
# Issue 21, item 5: refits at the paper's rates on the remade datasets (item 4), resumable:
# rerun the same command and each fit continues from its last epoch. Never into the
# package: the checkpoints go under $ROOT, and replace the packaged ones only by item 5's
# rule (at least the return-to-go on 95% of states, and the higher Spearman away from
# falls), and Hopper-mask2's causal one only after the pre-registered run that uses it.
#   bash benchmarks/refits.sh causal     # the three causal refits, the paper's rule for p
#   bash benchmarks/refits.sh box        # the same three with --propensity box (item 2)
#   bash benchmarks/refits.sh cql        # CQL at the small budget, all 16 MuJoCo IDs
#   bash benchmarks/refits.sh cql 1/2    # ... the 1st of 2 parts of them (one a core)
# One fit a process, one thread: run two of these commands at once on two cores.
# Then the rule, each refit against the registered one on the refit's data:
#   python -m potentials.replacement ~/.cache/confounded-envs/refits/paper [--out FILE]
#   python -m potentials.replacement ~/.cache/confounded-envs/refits/box --against ~/.cache/confounded-envs/refits/paper
# the curves, early stops and costs (issue 21: "show the curve"):
#   python benchmarks/fit_curves.py ~/.cache/confounded-envs/refits/paper --out docs/results/refits/paper
# and the winners into the package (a potential a benchmark run trained on is kept out;
# see its docstring), after --dry-run:
#   python -m potentials.install_refits ~/.cache/confounded-envs/refits/paper --dry-run
set -euo pipefail
ROOT=${REFITS_ROOT:-$HOME/.cache/confounded-envs/refits}
THREE=(ConfoundedHopper-v5-mask2 ConfoundedWalker2d-v5-mask6 ConfoundedHalfCheetah-v5-mask1)
envs() { for e in "$@"; do printf -- '--env\n%s\n' "$e"; done; }
case ${1:?give causal, box or cql} in
  causal) mapfile -t E < <(envs "${THREE[@]}")
          python scripts/pretrain_potentials.py --budget refit --methods causal --out "$ROOT/paper" "${E[@]}" ;;
  box)    mapfile -t E < <(envs "${THREE[@]}")
          python scripts/pretrain_potentials.py --budget refit --methods causal --propensity box \
            --out "$ROOT/box" "${E[@]}" ;;
  cql)    part=${2:-1/1}  # K/N: every N-th ID from the K-th, so two parts share the work
          [[ $part =~ ^[1-9][0-9]*/[1-9][0-9]*$ ]] && (( ${part%/*} <= ${part#*/} )) ||
            { echo "give the part as K/N with 1 <= K <= N, e.g. 1/2 (got '$part')" >&2; exit 2; }
          # a plain substitution, so that a failing python stops the script (set -e)
          ids=$(python -c "
import confounded_envs as c
k, n = map(int, '$part'.split('/'))
ids = [i for i in c.ENV_IDS if 'Adroit' not in i]
[print(f'--env\n{i}') for i in ids[k - 1 :: n]]")
          mapfile -t E <<< "$ids"
          [ -n "$ids" ] || { echo "no MuJoCo IDs in part $part" >&2; exit 2; }
          python scripts/pretrain_potentials.py --budget refit --methods cql --out "$ROOT/paper" "${E[@]}" ;;
  *) echo "give causal, box or cql" >&2; exit 2 ;;
esac
