# Plan: recurrent SAC (the paper's fourth learner) against the evidence run's arms on
# ConfoundedHopper-v5-mask2 (issue 23, item 5). EXPLORATORY: the comparison is not part
# of the evidence run's pre-registered family. Committed before any of its runs:
#   bash benchmarks/recurrent_hopper_mask2.sh        # after the evidence run's stage 1
#   python -m confounded_envs.benchmark summarize ~/.cache/confounded-envs/hopper_mask2 \
#       --plan docs/results/plan_recurrent_hopper_mask2.yaml
# Written 2026-12-18.
name: recurrent_hopper_mask2
env: ConfoundedHopper-v5-mask2
budget_steps: 80000         # not the evidence run's 300,000: see "Cost" below
eval_every: 4000            # the evidence plan's cadence and episodes
eval_episodes: 10
arms:
  recurrent: 3              # seeds 0-2, the paper's count for Recurrent SAC
  none: 10                  # the evidence run's stage-1 seeds, scored at 80,000 steps
  causal: 10
primary:
  comparison: recurrent - none
  metric: final_window      # the evidence plan's metric: the last ceil(10%) of the
  alternative: two-sided    #   evaluations up to 80,000: the last 2 (76k, 80k)
  alpha: 0.05
secondary:
  alpha: 0.05
  comparisons:
    - recurrent - causal    # memory against causal shaping
notes: |
  Question. Does remembering the past (recurrent SAC: GRU encoders of observation,
  previous action and previous reward; docs/benchmark.md, "Recurrent SAC") do better on
  the masked Hopper than SAC without memory, and than causal shaping, at one budget?
  The paper reports Recurrent SAC at 2432 +- 1067 against the baseline's 1450 +- 1123 and
  causal's 2762 +- 836 on this setting at 1M steps (3 seeds for Recurrent SAC).

  Power. Three seeds is the paper's count; the plan does not pretend they have power: at
  Hopper's spread (final-window sd about 200-700 at 170-300k, docs/results/pilot/), Welch's
  t with 3 against 10 seeds (its df near 2-3) reaches p < 0.05 about half the time only
  for an effect near d = 2.5. So this comparison is
  reported with its interval as exploratory, and a p above 0.05 says "no large effect
  seen", not "no effect". Two-sided: memory may as well hurt (the paper saw it fail on
  Walker2d, Ant and Relocate).

  Cost (benchmarks/sac_throughput.py --grid recurrent, docs/results/
  sac_throughput_recurrent.md, 3 interleaved rounds): the recurrent engine trains 9.1
  seed-steps per CPU-second with 3 seeds stacked (7.9 with one) on this 2-core AVX2
  machine, against 42.5 for the batched feed-forward engine and 28.9 for SB3, because its
  encoders step 51 times a segment and its heads see 16 x 50 = 800 transitions. The
  evidence budget, 3 x 300,000 seed-steps, would be about 27 CPU-hours, over the issue's
  10. So the budget is 80,000 steps: 3 x 80,000 / 9.1 is about 7.3 CPU-hours, and the evidence run's arms are scored at the same 80,000 steps (the plan's
  budget caps their evaluations). Nothing here is chosen after seeing a result: the
  evidence arms' results at 80,000 are not looked at before this file is committed.

  Protocol. The evidence plan's (docs/results/plan_hopper_mask2.yaml): the paper's SAC
  table, evaluation every 4,000 steps with 10 deterministic episodes on the protocol's
  eval seeds, warm-up 5,000; the recurrent engine's own settings are the paper's batch
  16 and step size 50 (`--seq-batch 16 --seq-len 50`), the actor every 2nd update,
  fp32, snapshots every 10,000 steps, two processes (seeds 0-1 and seed 2). Run by
  `bash benchmarks/recurrent_hopper_mask2.sh` into the evidence run's results tree,
  after the evidence run's stage 1 (which has the cores first).
