"""TensorBoard logs of benchmark runs (``benchmark run --tensorboard-log DIR``).

One TensorBoard run per run folder, named like it: ``DIR/<env>/<method>/seed<k>``, so
``tensorboard --logdir DIR`` lists the runs as the results tree does. The CSV files stay
the record (``summarize`` reads them); these scalars are for watching runs:

- ``eval/return_mean``, ``eval/return_std``: the true (unshaped) deterministic
  evaluation return at each evaluation;
- ``train/episode_return`` (true), ``train/episode_shaped_return`` (what the learner
  saw), ``train/episode_length``, and the shaping term's per-step ``train/shaping_mean``
  and ``train/shaping_std`` over each training episode;
- ``losses/critic_loss``, ``losses/actor_loss``: SAC's losses every
  :data:`LOSS_EVERY` steps.

A resumed run writes with ``purge_step`` just after its snapshot, so TensorBoard drops
what the stopped process logged after it, as ``truncate`` does for the CSVs.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from confounded_envs.errors import UserError

__all__ = ["LOSS_EVERY", "TENSORBOARD_MISSING", "TensorBoardLog", "check_log_dir"]

LOSS_EVERY = 1_000  # steps between loss points: a 1M-step run has 1,000 of them
TENSORBOARD_MISSING = (
    "--tensorboard-log needs the tensorboard package: "
    'pip install "confounded-envs[tensorboard]" (or pip install tensorboard)'
)


def _summary_writer() -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch's module imports tensorboard
        raise UserError(TENSORBOARD_MISSING) from None
    return SummaryWriter


def check_log_dir(directory: str | Path) -> Path:
    """Fail before training: the package is missing, or ``directory`` cannot be written.

    Raises:
        UserError: naming the install command or the directory.
    """
    _summary_writer()
    path = Path(directory).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-check-"):
            pass
    except OSError as e:
        raise UserError(
            f"--tensorboard-log {directory}: cannot write there ({e.strerror}); "
            "give a directory you can write to"
        ) from None
    return path


class TensorBoardLog:
    """The TensorBoard run of one run folder.

    Args:
        root: ``--tensorboard-log``.
        env, method, seed: the run folder's names (``OUT/<env>/<method>/seed<k>``).
        resume_step: the snapshot's step when resuming (events after it are purged),
            else 0.
    """

    def __init__(self, root: str | Path, env: str, method: str, seed: int, resume_step: int = 0):
        self.dir = Path(root).expanduser() / env / method / f"seed{seed}"
        writer = _summary_writer()
        # Steps up to the snapshot's were logged before it was taken: keep them, purge after.
        purge = resume_step + 1 if resume_step else None
        self._w = writer(log_dir=os.fspath(self.dir), purge_step=purge, flush_secs=60)

    def eval(self, t: int, returns: np.ndarray) -> None:
        r = np.asarray(returns, dtype=np.float64)
        self._w.add_scalar("eval/return_mean", float(r.mean()), t)
        self._w.add_scalar("eval/return_std", float(r.std()), t)

    def episode(self, t: int, ret: float, length: int, shaped: float, shaping_sq: float) -> None:
        """One training episode; ``shaping_sq`` is the sum of its squared shaping terms."""
        self._w.add_scalar("train/episode_return", float(ret), t)
        self._w.add_scalar("train/episode_shaped_return", float(shaped), t)
        self._w.add_scalar("train/episode_length", int(length), t)
        if length:
            mean = (shaped - ret) / length
            var = max(shaping_sq / length - mean * mean, 0.0)  # rounding can dip below 0
            self._w.add_scalar("train/shaping_mean", mean, t)
            self._w.add_scalar("train/shaping_std", math.sqrt(var), t)

    def losses(self, t: int, values: Mapping[str, float]) -> None:
        for name, value in values.items():
            if math.isfinite(value):
                self._w.add_scalar(f"losses/{name}", float(value), t)

    def flush(self) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.close()
