"""Where jobs run: in this process, in local worker processes, or as Ray tasks on a cluster.

Executors run *units* (:func:`~confounded_envs.benchmark.engines.make_units`): one SB3
job, or the seeds one batched process trains. All call
:func:`~confounded_envs.benchmark.engines.run_unit` and so write the same results tree; a
failing unit reports its jobs as ``status="failed"`` without stopping the others. With
Ray, ``--out`` must be a path every node can write (a shared filesystem), and the
package must be installed on every node.
"""

from __future__ import annotations

import signal
import sys
import traceback
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context

from confounded_envs.benchmark.config import RunConfig
from confounded_envs.benchmark.engines import MAX_SEEDS_PER_PROCESS, Unit, make_units, run_unit
from confounded_envs.benchmark.runner import JobResult
from confounded_envs.errors import UserError

__all__ = ["EXECUTORS", "run_jobs", "LocalExecutor", "RayExecutor"]

EXECUTORS = ("local", "ray")
RAY_MISSING = (
    "the ray executor needs Ray: pip install 'confounded-envs[ray]' (or pip install 'ray[default]')"
)


def _failed(unit: Unit, error: BaseException) -> list[JobResult]:
    # A mistake in the input says what to fix; only a bug needs its traceback.
    text = (
        f"error: {error}"
        if isinstance(error, UserError)
        else "".join(traceback.format_exception(type(error), error, error.__traceback__))
    )
    return [JobResult.of(cfg, "failed", error=text) for cfg in unit]


def _worker_init() -> None:
    # One torch thread per job: N parallel jobs on N cores instead of N jobs fighting
    # over N * cores threads.
    import torch

    torch.set_num_threads(1)


def _ignore_sigint() -> None:
    """In a worker process: leave Ctrl-C (sent to the whole process group) to the main
    process, which stops the workers; no worker prints a traceback of its own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Start no queued job and end the running ones (they ignore Ctrl-C).

    Safe mid-job: rows are written as whole lines and snapshots swapped in complete,
    so rerunning the command resumes from the last snapshot.
    """
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    # Before shutdown, which forgets the processes.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()


def _run_safely(unit: Unit, progress: str) -> list[JobResult]:
    try:
        return run_unit(unit, progress=progress)
    except Exception as e:  # report, keep the other units going
        return _failed(unit, e)


def _run_in_worker(unit: Unit) -> list[JobResult]:
    _worker_init()
    return _run_safely(unit, "log")


def _init_local_worker() -> None:
    _ignore_sigint()
    _worker_init()


class LocalExecutor:
    """Jobs in ``workers`` processes (spawned: MuJoCo and torch do not like being forked).

    ``workers=1`` runs the jobs one after another in this process, with a step bar.
    """

    def __init__(self, workers: int = 1):
        self.workers = max(1, int(workers))

    def map(self, units: Sequence[Unit]) -> Iterator[list[JobResult]]:
        if self.workers == 1:
            # One thread here too: torch's default (all cores) next to any other busy
            # process makes its threads wait on each other; SAC ran 30x slower that way.
            _worker_init()
            for unit in units:
                yield _run_safely(unit, "bar")
            return
        with ProcessPoolExecutor(
            self.workers, mp_context=get_context("spawn"), initializer=_init_local_worker
        ) as pool:
            futures = {pool.submit(_run_in_worker, unit): unit for unit in units}
            try:
                for fut in as_completed(futures):
                    try:
                        yield fut.result()
                    except Exception as e:  # the worker process itself died
                        yield _failed(futures[fut], e)
            except KeyboardInterrupt:
                _stop_workers(pool)
                raise


class RayExecutor:
    """Each job as a Ray task (1 CPU) on the cluster at ``address``.

    Args:
        address: ``"auto"`` (the running cluster, as ``ray start`` left it), a
            ``"ray://host:port"`` address, or ``"local"`` for a fresh local instance.
            Ignored when Ray is already initialised in this process.
        workers: CPUs of the local instance when ``address="local"``.
    """

    def __init__(self, address: str = "auto", workers: int | None = None):
        try:
            import ray
        except ImportError as e:
            raise ImportError(RAY_MISSING) from e
        self.ray = ray
        if not ray.is_initialized():
            if address == "local":
                ray.init(num_cpus=workers)
            else:
                ray.init(address=address)
        self._task = ray.remote(num_cpus=1)(_run_in_worker)

    def map(self, units: Sequence[Unit]) -> Iterator[list[JobResult]]:
        pending = {self._task.remote(unit): unit for unit in units}
        while pending:
            ready, _ = self.ray.wait(list(pending), num_returns=1)
            for ref in ready:
                unit = pending.pop(ref)
                try:
                    yield self.ray.get(ref)
                except Exception as e:  # the task's worker died
                    yield _failed(unit, e)


def run_jobs(
    configs: Sequence[RunConfig],
    executor: str = "local",
    workers: int = 1,
    ray_address: str = "auto",
    progress: bool = True,
    max_seeds: int = MAX_SEEDS_PER_PROCESS,
) -> list[JobResult]:
    """Run every job on the chosen executor; returns their results in completion order.

    Batched jobs are grouped into units of at most ``max_seeds`` seeds a process.
    """
    runner: LocalExecutor | RayExecutor
    if executor == "local":
        runner = LocalExecutor(workers)
    elif executor == "ray":
        runner = RayExecutor(ray_address, workers)
    else:
        raise UserError(f"unknown executor {executor!r}; choose from {', '.join(EXECUTORS)}")
    units = make_units(configs, workers, max_seeds)
    results = []
    bar = None
    if progress and len(configs) > 1:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(configs), desc="jobs", unit="job", file=sys.stderr)
    for unit_results in runner.map(units):
        results += unit_results
        if bar is not None:
            for res in unit_results:
                bar.set_postfix_str(f"{res.env}/{res.method}/seed{res.seed}: {res.status}")
            bar.update(len(unit_results))
    if bar is not None:
        bar.close()
    return results
