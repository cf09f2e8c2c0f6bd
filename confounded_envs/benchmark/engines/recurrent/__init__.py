"""The recurrent engine: recurrent SAC (the paper's fourth learner), seeds stacked.

Method ``recurrent`` runs here, chosen by the method: unshaped SAC on the masked
observation whose actor and critic each read a GRU summary of the history of
observations, actions and rewards (``nets.py``), trained on segments of ``seq_len``
transitions that never cross an episode's end (``buffer.py``, ``sac.py``), in the
batched engine's lockstep loop (``runner.py``). It writes the same run folders as the
other engines. docs/benchmark.md, "Recurrent SAC", says what follows the paper and
what follows Ni et al. 2022.
"""
