"""potentials: offline data and reward-shaping potentials for the confounded tasks.

- ``potentials.collect``: make the offline datasets locally (Minari format,
  full observations, behaviour policy that sees the full state);
  ``python -m potentials.collect --help``.
- ``potentials.transitions``: the one data path (``load_transitions``) shared by
  fitting, diagnostics and tests; masks come from ``confounded_envs.masks``.
- ``potentials.minari_io``: finding local / official Minari datasets and writing new ones.

Nothing heavy is imported here (no torch, no stable-baselines3).
"""
