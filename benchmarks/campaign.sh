#!/usr/bin/env bash
# The whole CPU campaign in its order, resumable: each session starts it again with
#   nohup bash benchmarks/campaign.sh >> ~/.cache/confounded-envs/campaign.log 2>&1 &
# and it goes on where the last one was killed. Each phase is itself resumable; a phase
# that finished leaves $DONE/<phase> and is skipped. Two processes at a time, one a core.
# Where it stands: python benchmarks/campaign_status.py [--runs]
# Steps that edit the repository (copying logs, the datasets doc, the registry's
# reference scores, docs/results.md) are left to the session, which commits; the one
# exception is the v1 samples, which the refits need (see below).
#   1. evidence (issue 20): stage 1, its verdict (verdict_stage1.md), stage 2 only on
#      "continue", then the plan's final verdict (verdict_final.md). A verdict that fails
#      (summarize exits non-zero) does not hold up the phases after the evidence: they
#      go on, and the next start retries the evidence's verdict and stage 2 first.
#   2. the datasets' v1 remake (issue 21 item 4), two lanes, then the v1 samples
#   3. the refits (issue 21 item 5): paper-rule and box causal side by side, then CQL
#      (a failure in 2 or 3 lets 4 go on; the next start retries them first)
#   4. lane a: SAC references Walker2d, Ant (issue 22 item 4);
#      lane b: SAC reference HalfCheetah, then recurrent SAC (issue 23 item 5)
set -euo pipefail
cd "$(dirname "$0")/.."
# The checkout's packages, even where the editable install was lost with a new work tree
# (scripts run as `python scripts/x.py` do not see the repo root otherwise).
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
CACHE=$HOME/.cache/confounded-envs
DONE=$CACHE/campaign
mkdir -p "$DONE" "$CACHE/hopper_mask2"
exec 9> "$DONE/lock"
if ! flock -n 9; then echo "[campaign] another campaign is running" >&2; exit 1; fi
# A run started by hand (not under this lock) would be run twice at once: refuse.
if pgrep -f "confounded_envs.benchmark run|potentials.collect|potentials.fit|pretrain_potentials" > /dev/null; then
  echo "[campaign] a benchmark, collect or fit is already running (pgrep -af python)" >&2
  exit 1
fi
phase() {  # phase NAME COMMAND...: run unless done; mark done on success
  local name=$1; shift
  if [ -e "$DONE/$name" ]; then echo "[campaign] $name: done before"; return; fi
  echo "[campaign] $name: start $(date -u +%FT%TZ)"
  # explicit: under `phase ... || ...` bash ignores set -e inside the function
  if ! "$@"; then echo "[campaign] $name: FAILED $(date -u +%FT%TZ)" >&2; return 1; fi
  date -u +%FT%TZ > "$DONE/$name"
  echo "[campaign] $name: done $(date -u +%FT%TZ)"
}
verdict() {  # verdict FILE: the plan applied to the runs on disk
  python -m confounded_envs.benchmark summarize "$CACHE/hopper_mask2" \
    --plan docs/results/plan_hopper_mask2.yaml > "$CACHE/hopper_mask2/$1"
}
stage2() {
  local v=$CACHE/hopper_mask2/verdict_stage1.md
  [ -s "$v" ] || { echo "[campaign] no verdict in $v: rerun the verdict phase" >&2; return 1; }
  if grep -q '^\*\*Verdict of the plan: continue to stage 2\.\*\*' "$v"; then
    bash benchmarks/hopper_mask2.sh 2 >> "$CACHE/hopper_mask2/stage2.log" 2>&1
  else
    echo "[campaign] stage 1's verdict is not 'continue': no stage 2"
  fi
}
both() {  # both COMMAND-A COMMAND-B: run them at once; fail if either fails, after both end
  bash -c "$1" & local a=$!
  bash -c "$2" & local b=$!
  local rc=0
  wait $a || rc=$?
  wait $b || rc=$?
  return $rc
}
refits() {  # && : set -e does not hold inside a phase's command (it runs under `if !`)
  both "bash benchmarks/refits.sh causal >> '$CACHE/refits_causal.log' 2>&1" \
       "bash benchmarks/refits.sh box >> '$CACHE/refits_box.log' 2>&1" &&
  both "bash benchmarks/refits.sh cql 1/2 >> '$CACHE/refits_cql.log' 2>&1" \
       "bash benchmarks/refits.sh cql 2/2 >> '$CACHE/refits_cql_2.log' 2>&1"
}
lanes() {
  both "bash benchmarks/reference_runs.sh Walker2d-v5 Ant-v5 >> '$CACHE/refs_a.log' 2>&1" \
       "bash benchmarks/reference_runs.sh HalfCheetah-v5 >> '$CACHE/refs_b.log' 2>&1 &&
        WORKERS=1 bash benchmarks/recurrent_hopper_mask2.sh >> '$CACHE/recurrent.log' 2>&1"
}
phase evidence_stage1 bash -c "bash benchmarks/hopper_mask2.sh 1 >> '$CACHE/hopper_mask2/stage1.log' 2>&1"
evidence_after_stage1() {  # chained: set -e does not hold under the `||` below
  phase evidence_verdict verdict verdict_stage1.md &&
    phase evidence_stage2 stage2 &&
    phase evidence_final_verdict verdict verdict_final.md
}
failed=0
evidence_after_stage1 || { failed=1; echo "[campaign] the evidence's verdict or stage 2 failed (above): on with the datasets" >&2; }
datasets_and_refits() {  # chained, as above; the refits need the datasets and samples
  phase remake_datasets bash benchmarks/remake_datasets.sh both &&
    # Not a phase: it writes tests/data/*_sample_v1.npz into the work tree, which a new
    # session's checkout lacks until they are committed; seeded, so rewritten identically.
    bash benchmarks/remake_datasets.sh samples &&
    phase refits refits
}
# The references and recurrent SAC need neither: a failed remake (a task short of its
# target at its cap) or refit must not leave the cores idle until a session fixes it.
datasets_and_refits || { failed=1; echo "[campaign] the datasets or refits failed (above): on with the references" >&2; }
phase refs_and_recurrent lanes
if [ $failed = 1 ]; then
  echo "[campaign] ended $(date -u +%FT%TZ) with failures (above): fix them and start it again" >&2
  exit 1
fi
echo "[campaign] all phases done $(date -u +%FT%TZ)"
