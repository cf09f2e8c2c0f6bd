"""potentials: offline data and reward-shaping potentials for the confounded tasks.

- ``potentials.collect``: make the offline datasets locally (Minari format,
  full observations, behaviour policy that sees the full state);
  ``python -m potentials.collect --help``.
- ``potentials.transitions``: the one data path (``load_transitions``) shared by
  fitting, diagnostics and tests; masks come from ``confounded_envs.masks``.
- ``potentials.minari_io``: finding local / official Minari datasets and writing new ones;
  ``potentials.dataset_ids``: their names and versions.
- ``potentials.replacement``: whether a refit replaces the registered checkpoint (sound on
  95% of its data, better ranked away from falls; ``python -m potentials.replacement DIR``);
  ``potentials.install_refits``: the winners into the package, never a potential that a
  benchmark run trained on while the run is unfinished.

Nothing heavy is imported here (no torch, no stable-baselines3).
"""
