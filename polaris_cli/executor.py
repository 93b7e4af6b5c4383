"""Executors run independent trials in parallel behind one small interface.

``polaris eval``, ``train``, ``tune-cmp`` and ``calibrate-imu`` hand a picklable function
and a list of work items to an executor and get ``(index, result)`` pairs back as they
finish.  Three executors: in-process (one worker), a local process pool, and Ray (a
local instance or a cluster, ``--executor ray``).  Results never depend on the executor:
every item carries its own seed.  An executor keeps its workers until ``close()`` (or
the end of a ``with`` block), so training's rounds reuse warm worker processes.
"""

from __future__ import annotations

import itertools
import logging
import multiprocessing as mp
import os
import signal
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Protocol, TypeVar

from polaris_cli.errors import ParameterError, UnknownNameError

T = TypeVar("T")
R = TypeVar("R")
E = TypeVar("E", bound="_Closing")


class Executor(Protocol):
    """Runs ``fn`` over ``items``; yields ``(index, result)`` in completion order."""

    workers: int

    def imap(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...


class _Closing:
    """``with executor:`` closes it however the block ends."""

    def close(self) -> None:
        pass

    def __enter__(self: E) -> E:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(_Closing):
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


def _one_thread() -> None:
    """One BLAS/torch thread per worker: workers, not threads, use the cores."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a core dependency
        pass


def _init_worker() -> None:
    _die_with_parent()
    # Ctrl-C reaches the whole process group: the parent handles it (keeps what
    # finished, cancels the rest); workers ignore it rather than die mid-trial.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _one_thread()


class ProcessExecutor(_Closing):
    """A pool of worker processes (fork where available, so startup is cheap), started
    on the first ``imap`` and kept until ``close()``: a long-lived worker keeps the
    backend's per-process caches (pybullet builds its world once per process)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def imap(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        if self._pool is None:
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context(method),
                                             initializer=_init_worker)
        pool = self._pool
        pending: dict[Future[R], int] = {}
        try:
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
        finally:  # also on Ctrl-C or an error: queued work is dropped
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        """Running trials finish; the workers exit."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _run_batch(fn: Callable[[T], R], items: list[T]) -> tuple[list[R], float]:
    """A Ray task: several trials in one worker, and the seconds they took."""
    _one_thread()
    t0 = time.perf_counter()
    out = [fn(item) for item in items]
    return out, time.perf_counter() - t0


def _check_reachable(address: str) -> None:
    """A HOST:PORT that takes no connection within 5 s is refused now: Ray itself
    would retry for minutes before it gave up."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and the like: Ray resolves them and fails fast
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as e:
        raise ParameterError(f"--address {address}: nothing answers there ({e}); start the "
                             "cluster's head with `ray start --head` and give the address "
                             "it prints") from None


class RayExecutor(_Closing):
    """Trials as Ray tasks on a cluster (``--address``/$RAY_ADDRESS) or a local instance.

    A task is one trial until the first ones report how long a trial takes; after
    that each task carries enough trials for about ``task_s`` seconds of work, so
    Ray's per-task overhead (milliseconds) stays small next to the physics.  At most
    ``2 x`` the cluster's CPUs tasks are in flight: results stream back as they finish
    and Ctrl-C cancels only what was queued.  Each worker process builds its own
    simulator client (the trial function does), and reuses it task after task.
    Every node needs the same ``polaris`` installed (and any robot folder it names).
    """

    def __init__(self, workers: int, address: str | None = None, task_s: float = 1.0) -> None:
        try:
            import ray
        except ImportError:
            raise ParameterError("--executor ray: ray is not installed; pip install "
                                 "'polaris[ray]' or use --executor local") from None
        self._ray = ray
        self.task_s = task_s
        address = address or os.environ.get("RAY_ADDRESS") or None
        self._owns = not ray.is_initialized()
        if self._owns:
            kw: dict[str, object] = dict(include_dashboard=False, log_to_driver=False,
                                         configure_logging=True, logging_level=logging.ERROR)
            if address:
                _check_reachable(address)
            try:
                if address:  # the cluster's nodes do not share our environment
                    env = {k: v for k, v in os.environ.items() if k.startswith("POLARIS_")}
                    ray.init(address=address, runtime_env={"env_vars": env}, **kw)
                else:
                    ray.init(num_cpus=workers, **kw)
            except (ConnectionError, ValueError, RuntimeError) as e:
                if not address:
                    raise ParameterError(f"--executor ray: a local Ray instance did not "
                                         f"start ({e}); use --executor local") from None
                raise ParameterError(
                    f"--address {address}: no Ray cluster answers there ({e}); start one "
                    "with `ray start --head` or leave --address out for a local "
                    "instance") from None
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1, max_retries=0)(_run_batch)

    def _batch(self, per_item: float | None) -> int:
        if per_item is None:
            return 1
        return max(1, min(64, round(self.task_s / max(per_item, 1e-6))))

    def imap(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R]]:
        ray = self._ray
        fn_ref = ray.put(fn)  # shipped to the object store once, not with every task
        it = iter(enumerate(items))
        pending: dict[object, list[int]] = {}
        per_item: float | None = None  # seconds per trial, from the finished tasks

        def submit() -> bool:
            batch = list(itertools.islice(it, self._batch(per_item)))
            if batch:
                ref = self._task.remote(fn_ref, [x for _, x in batch])
                pending[ref] = [i for i, _ in batch]
            return bool(batch)

        try:
            while len(pending) < 2 * self.workers and submit():
                pass
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    idx = pending.pop(ref)
                    try:
                        results, seconds = ray.get(ref)
                    except ray.exceptions.RayTaskError as e:  # the trial's own error
                        cause = getattr(e, "cause", None)
                        if isinstance(cause, BaseException):
                            raise cause from None
                        raise
                    t = seconds / max(1, len(results))
                    per_item = t if per_item is None else 0.7 * per_item + 0.3 * t
                    yield from zip(idx, results, strict=True)
                while len(pending) < 2 * self.workers and submit():
                    pass
        finally:  # Ctrl-C or an error: drop what is queued
            for ref in pending:
                ray.cancel(ref)

    def close(self) -> None:
        """Stop the local Ray instance this executor started (a cluster stays up)."""
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False


#: what ``--executor`` accepts (also read from $POLARIS_EXECUTOR)
EXECUTORS = ("local", "ray")


def make_executor(workers: int, kind: str | None = None,
                  address: str | None = None) -> Executor:
    """The executor ``--executor`` / ``--workers`` / ``--address`` name.

    ``local`` (default, or $POLARIS_EXECUTOR): ``workers`` = 1 runs in-process; more
    uses a process pool, at most one per core (more only adds processes that each
    import torch and pybullet).  ``ray``: a Ray cluster at ``address`` (or
    $RAY_ADDRESS), else a local Ray instance with ``workers`` CPUs.  Results never
    depend on any of these.
    """
    kind = kind or os.environ.get("POLARIS_EXECUTOR") or "local"
    if kind not in EXECUTORS:
        raise UnknownNameError("executor", kind, list(EXECUTORS))
    if workers < 1:
        raise ParameterError(f"--workers {workers} must be >= 1")
    if kind == "ray":
        return RayExecutor(workers, address)
    if address is not None:
        raise ParameterError(f"--address {address}: only with --executor ray")
    cores = os.cpu_count() or 1
    if workers > cores:
        warnings.warn(f"--workers {workers}: this machine has {cores} cores; using {cores}",
                      stacklevel=2)
        workers = cores
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)
