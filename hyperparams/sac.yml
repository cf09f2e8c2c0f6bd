# rl-zoo3 hyperparameters (SAC) for the confounded IDs: the paper's SAC table where stock
# SB3 SAC can express it. Train with (README, "rl-zoo3"):
#   python -m rl_zoo3.train --algo sac --env ConfoundedHopper-v5-mask2 \
#       --gym-packages confounded_envs --conf-file hyperparams/sac.yml \
#       --env-kwargs shaping:"'causal'" --eval-env-kwargs shaping:None
#
# Differences from the paper's table and from `python -m confounded_envs.benchmark run`:
# - one learning rate, 3e-4, for the actor and the critics: stock SAC has one (the paper,
#   and the benchmark's SplitLRSAC, train the critics at 1e-3);
# - the actor is updated every step: SB3's SAC cannot delay it (the paper's policy
#   frequency 2; the benchmark's batched engine does);
# - a plain 256x256 MLP (the paper lists 2 residual blocks; the benchmark's default is the
#   plain net too, --residual-blocks 2 gives the paper's);
# - the zoo's own evaluation (EvalCallback, its seeds), not the protocol's fixed eval seeds.
# Caveat: give the eval env shaping:None (--eval-env-kwargs), or the zoo's evaluations
# score the *shaped* return (its eval env otherwise gets the training env's kwargs).
# Caveat: the zoo's training curve (rollout/ep_rew_mean, monitor.csv's r) is the *shaped*
# return; monitor_kwargs below adds the true one, monitor.csv's original_return column
# (every confounded env, shaped or not, reports it in info). Run in a fresh venv:
# docs/results/zoo_smoke/.
default: &paper
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 512
  learning_starts: 5000
  ent_coef: 0.2
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[256, 256])"
  monitor_kwargs: "dict(info_keywords=('original_return',))"

ConfoundedHopper-v5-mask1: *paper
ConfoundedHopper-v5-mask2: *paper
ConfoundedHopper-v5-mask3: *paper
ConfoundedHopper-v5-mask5: *paper
ConfoundedHopper-v5-mask7: *paper
ConfoundedHopper-v5-mask5_6: *paper
ConfoundedHopper-v5-mask1_2_3_4: *paper
ConfoundedHopper-v5-mask7_8_9_10: *paper
ConfoundedHalfCheetah-v5-mask1: *paper
ConfoundedHalfCheetah-v5-mask3: *paper
ConfoundedHalfCheetah-v5-mask8: *paper
ConfoundedWalker2d-v5-mask10: *paper
ConfoundedWalker2d-v5-mask6: *paper
ConfoundedWalker2d-v5-mask8: *paper
ConfoundedAnt-v5-mask13: *paper
ConfoundedAnt-v5-mask16: *paper
ConfoundedAdroitHandDoor-v1-mask1: *paper
ConfoundedAdroitHandRelocate-v1-mask36: *paper
