"""Executors run independent trials in parallel behind one small interface.

``polaris eval`` and ``polaris train`` hand a picklable function and a list of work
items to an executor and get ``(index, result)`` pairs back as they finish, so a
cluster engine (Ray, Dask, a batch queue) can be slotted in by implementing ``imap``.
Results never depend on the executor: every item carries its own seed.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Protocol, TypeVar

from polaris_cli.errors import ParameterError

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    """Runs ``fn`` over ``items``; yields ``(index, result)`` in completion order."""

    workers: int

    def imap(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]: ...


class SerialExecutor:
    """In-process, one at a time: the reference every other executor must match."""

    workers = 1

    def imap(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        for i, item in enumerate(items):
            yield i, fn(item)


def _die_with_parent() -> None:
    """Linux: the kernel sends this worker SIGKILL when its parent dies, however it
    dies (a timeout's SIGKILL included), so no orphaned pool lives on."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl
        return
    if os.getppid() == 1:  # the parent died before prctl took effect
        os._exit(1)


def _init_worker() -> None:
    _die_with_parent()
    # Ctrl-C reaches the whole process group: the parent handles it (keeps what
    # finished, cancels the rest); workers ignore it rather than die mid-trial.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One BLAS/torch thread per process: workers, not threads, use the cores.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a core dependency
        pass


class ProcessExecutor:
    """A pool of worker processes (fork where available, so startup is cheap)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def imap(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(method)
        pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init_worker)
        try:
            pending: dict[Future[R], int] = {}
            it = iter(enumerate(items))
            # keep a bounded number in flight so Ctrl-C stops quickly
            for i, item in it:
                pending[pool.submit(fn, item)] = i
                if len(pending) >= 4 * self.workers:
                    break
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    idx = pending.pop(fut)
                    yield idx, fut.result()
                    nxt = next(it, None)
                    if nxt is not None:
                        pending[pool.submit(fn, nxt[1])] = nxt[0]
        finally:  # also on Ctrl-C: queued work is dropped, running trials finish
            pool.shutdown(wait=True, cancel_futures=True)


def make_executor(workers: int) -> Executor:
    """``workers`` = 1 runs in-process; more uses a process pool, at most one per core
    (more only adds processes that each import torch and pybullet; results never depend
    on the count)."""
    if workers < 1:
        raise ParameterError(f"--workers {workers} must be >= 1")
    cores = os.cpu_count() or 1
    if workers > cores:
        warnings.warn(f"--workers {workers}: this machine has {cores} cores; using {cores}",
                      stacklevel=2)
        workers = cores
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)
