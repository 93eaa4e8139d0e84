"""Execution engines: the same stream of tasks run in this process or on Dask.

An engine takes a task function ``fn`` and ``(key, args)`` pairs and yields ``(key, result)``
as each task finishes (not in submission order). A task may also be ``(key, args, after)``:
it runs once the task ``after`` (the key of a task earlier in the same stream) has finished,
as ``fn(*args, result_of_after)`` (`ReadyQueue`; the mechanics workspace's continuation in
r: a circle starts from its neighbouring circle's solutions). Two engines:

* `SerialEngine`: the plain loop in this process (``--workers 1`` without ``--scheduler``);
* `DaskEngine`: Dask's ``distributed`` scheduler. ``scheduler="local"`` starts a
  ``distributed.LocalCluster`` of ``workers`` worker processes (one thread each) listening
  on 127.0.0.1 only, and stops it on `close`; ``scheduler="tcp://HOST:PORT"`` connects to
  an existing cluster (``dask scheduler`` / ``dask worker ADDRESS``, see the README), which
  is left running. Results stream back with ``distributed.as_completed``.

Failures: a task function should return its own failure record rather than raise; an
exception it raises anyway is retried ``retries`` times (``Client.submit(retries=...)``),
then handed to ``on_error(key, message)``, whose return value is yielded as the result.
When a worker process dies (killed, out of memory), the scheduler reschedules the tasks it
held on the other workers; only after ``ALLOWED_FAILURES`` such deaths of one task is it
given up (``distributed.KilledWorker``, also passed to ``on_error``). A scheduler that
cannot be reached within ``timeout`` seconds is a one-line `ProblemError` (CLI exit 2).

Worker-local state: the compiled NLPs live in module-level caches of
`hybrid_casadi.statics` and `hybrid_casadi.ik`, i.e. once per worker process; a task
builds an NLP only the first time its structure is seen by that process.
"""

from __future__ import annotations

import bisect
import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .. import interrupts
from ..validation import ProblemError

ALLOWED_FAILURES = 3
"""Worker deaths a task survives before it is given up (``distributed.scheduler.allowed-failures``)."""
RETRIES = 2
"""Re-runs of a task whose function raised (``Client.submit(retries=...)``)."""
CONNECT_TIMEOUT = 10.0
"""s: how long to wait for a ``--scheduler`` address to answer (the environment variable
``HYBRID_CASADI_CONNECT_TIMEOUT`` overrides it)."""


def connect_timeout() -> float:
    """s: `CONNECT_TIMEOUT`, or ``HYBRID_CASADI_CONNECT_TIMEOUT`` when set to a positive number."""
    text = os.environ.get("HYBRID_CASADI_CONNECT_TIMEOUT")
    if text is None:
        return CONNECT_TIMEOUT
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ProblemError(f"HYBRID_CASADI_CONNECT_TIMEOUT={text!r}: expected a positive number of seconds")
    return value

ErrorHandler = Callable[[str, str], Any]


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _default_error(key: str, message: str) -> dict:
    return {"status": "failed", "reason": message}


def _split(item) -> tuple[str, tuple, str | None]:
    """``(key, args)`` or ``(key, args, after)`` as ``(key, args, after or None)``."""
    if len(item) == 2:
        return item[0], tuple(item[1]), None
    key, args, after = item
    return key, tuple(args), after


class ReadyQueue:
    """The tasks of a stream in the order they may start: a task with ``after`` waits until
    that task's result is `done`, then joins the queue at its own place in the stream's order
    (so a caller's order, e.g. longest first, holds among the tasks that can run).

    Examples
    --------
    >>> q = ReadyQueue([("a", (1,)), ("b", (2,), "a"), ("c", (3,))])
    >>> q.pop(), q.pop(), q.pop()
    (('a', (1,)), ('c', (3,)), None)
    >>> q.done("a", 10)
    >>> q.pop(), len(q)
    (('b', (2, 10)), 0)
    """

    def __init__(self, tasks: Iterable) -> None:
        self._ready: list[tuple[int, str, tuple]] = []
        self._waiting: dict[str, list[tuple[int, str, tuple]]] = {}
        seen: set[str] = set()
        for i, item in enumerate(tasks):
            key, args, after = _split(item)
            if after is None:
                self._ready.append((i, key, args))
            elif after not in seen:
                raise ValueError(f"task {key!r}: runs after {after!r}, which is not an earlier task")
            else:
                self._waiting.setdefault(after, []).append((i, key, args))
            seen.add(key)

    def pop(self) -> tuple[str, tuple] | None:
        """The next task that can start, ``(key, args)``, or None (none ready now)."""
        if not self._ready:
            return None
        _, key, args = self._ready.pop(0)
        return key, args

    def done(self, key: str, result) -> None:
        """Task ``key`` finished with ``result``: the tasks after it become ready."""
        for i, k, args in self._waiting.pop(key, []):
            bisect.insort(self._ready, (i, k, (*args, result)), key=lambda t: t[0])

    def __len__(self) -> int:
        return len(self._ready) + sum(len(w) for w in self._waiting.values())


class Engine:
    """Run ``fn(*args)`` for every ``(key, args)`` pair, yielding ``(key, result)`` as each ends.

    Attributes
    ----------
    name : str
        ``"serial"``, ``"local"`` (a local Dask cluster) or the scheduler address.
    workers : int
        Number of worker processes that run tasks.
    """

    name = "engine"
    workers = 1

    def run(self, fn: Callable[..., Any], tasks: Iterable[tuple[str, tuple]],
            on_error: ErrorHandler = _default_error) -> Iterator[tuple[str, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the engine's resources (a local cluster is stopped)."""

    def describe(self) -> dict:
        """Plain-JSON description (for manifests): ``engine``, ``scheduler``, ``workers``."""
        return {"engine": type(self).__name__, "scheduler": self.name, "workers": self.workers}

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialEngine(Engine):
    """Every task in this process, in submission order (the reference for the Dask engine).

    Examples
    --------
    >>> from hybrid_casadi.runs import SerialEngine
    >>> with SerialEngine() as e:
    ...     list(e.run(pow, [("a", (2, 3)), ("b", (3, 2))]))
    [('a', 8), ('b', 9)]
    """

    name = "serial"

    def run(self, fn, tasks, on_error: ErrorHandler = _default_error):
        queue = ReadyQueue(tasks)
        while (item := queue.pop()) is not None:
            key, args = item
            try:
                result = fn(*args)
            except (KeyboardInterrupt, ProblemError):
                raise
            except Exception as exc:  # noqa: BLE001 - reported like a Dask task error
                interrupts.reraise_if_interrupt(exc)  # a signal inside a C call is not a task error
                result = on_error(key, _one_line(f"{type(exc).__name__}: {exc}"))
            queue.done(key, result)
            yield key, result


class DaskEngine(Engine):
    """Tasks on a Dask ``distributed`` cluster: a new local one or an existing one.

    Parameters
    ----------
    scheduler : str
        ``"local"`` (start a ``LocalCluster`` on 127.0.0.1) or a scheduler address such as
        ``"tcp://10.0.0.5:8786"``.
    workers : int
        Worker processes of a local cluster (ignored for an existing cluster).
    timeout : float, optional
        s to wait for an existing scheduler before giving up (one-line `ProblemError`);
        default `connect_timeout`.
    retries : int
        Re-runs of a task whose function raised.
    """

    def __init__(self, scheduler: str = "local", workers: int = 2, timeout: float | None = None,
                 retries: int = RETRIES) -> None:
        timeout = connect_timeout() if timeout is None else float(timeout)
        if int(workers) < 1:
            raise ProblemError(f"--workers: {workers}: must be >= 1")
        scheduler = str(scheduler).strip()
        if scheduler != "local" and "://" not in scheduler:
            raise ProblemError(f"--scheduler: {scheduler!r}: expected 'local' or an address "
                               "such as tcp://HOST:PORT")
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - a dependency of the package
            raise ProblemError(f"--scheduler: Dask is not installed ({exc}); "
                               "pip install 'dask[distributed]'") from None
        self.retries = int(retries)
        self.cluster = self.client = None
        try:
            if scheduler == "local":
                import logging

                # the scheduler of a local cluster lives in this process and reads this now; the
                # nanny's MALLOC_TRIM_THRESHOLD_=65536 (memory back to the OS early) costs the IK's
                # allocation-heavy solves 10-14 % of a task's time, so glibc keeps its own trimming
                with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                                      "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
                    self.cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1,
                                                processes=True, host="127.0.0.1",
                                                dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
                self.client = Client(self.cluster, timeout=timeout)
                self.name = "local"
            else:
                try:
                    self.client = Client(scheduler, timeout=timeout)
                except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, bad address
                    raise ProblemError(f"--scheduler {scheduler}: no Dask scheduler reachable within "
                                       f"{timeout:g} s ({_one_line(exc)})") from None
                self.name = scheduler
        except BaseException:
            self.close()
            raise
        self.workers = self._count_workers(int(workers))

    def _count_threads(self) -> int:
        """Worker threads of the cluster now (the tasks kept in flight by `run`)."""
        try:
            return int(sum(self.client.nthreads().values())) or self.workers
        except Exception:  # noqa: BLE001
            return self.workers

    def _count_workers(self, default: int) -> int:
        try:
            return max(1, len(self.client.scheduler_info().get("workers", {})))
        except Exception:  # noqa: BLE001
            return default

    def worker_pids(self) -> dict:
        """``{worker address: process id}`` of the cluster's workers (``Client.run(os.getpid)``)."""
        return self.client.run(os.getpid)

    RECOUNT_SECONDS = 1.0
    """s: the cluster's worker threads are counted again at most this often (`run`)."""

    def run(self, fn, tasks, on_error: ErrorHandler = _default_error):
        """Greedy list scheduling in the given order: at most one task per worker thread is
        on the cluster at a time, and the next is submitted when one finishes. (Submitting
        all at once lets the scheduler queue two tasks on one worker before any has run; with
        circles of 5-180 s it put the two longest on the same worker: 2 workers 1.06x serial
        on six circles whose best split is 1.78x.) The threads are counted again as tasks
        finish (at most every `RECOUNT_SECONDS`), so workers that join a running cluster get
        tasks from the next completion on, and a cluster that shrank is not over-filled.
        Retries of a failed task (a dead worker included) stay Dask's."""
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        keys: dict = {}
        futures = []
        pending = ReadyQueue(tasks)
        in_flight = [0]
        slots = [max(1, self._count_threads()), time.monotonic()]  # count, when counted

        def fill() -> None:
            """Submit tasks until every worker thread counted has one."""
            if time.monotonic() - slots[1] >= self.RECOUNT_SECONDS:
                slots[:] = [max(1, self._count_threads()), time.monotonic()]
            while in_flight[0] < slots[0]:
                item = pending.pop()
                if item is None:
                    return
                key, args = item
                fut = self.client.submit(fn, *args, key=f"{key}-{token}", pure=False, retries=self.retries)
                keys[fut.key] = key
                futures.append(fut)
                done.add(fut)
                in_flight[0] += 1

        done = as_completed()
        fill()
        try:
            for fut in done:
                key = keys[fut.key]
                try:
                    result = fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, the task's own error
                    interrupts.reraise_if_interrupt(exc)
                    result = on_error(key, _one_line(f"{type(exc).__name__}: {exc}"))
                fut.release()
                in_flight[0] -= 1
                pending.done(key, result)
                fill()
                yield key, result
        finally:
            for fut in futures:  # an interrupted run leaves nothing queued on the cluster
                if not fut.done():
                    fut.cancel()

    def close(self) -> None:
        client, cluster = getattr(self, "client", None), self.cluster
        self.client = self.cluster = None
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                cluster.close()


def make_engine(scheduler: str | None = None, workers: int = 1, timeout: float | None = None) -> Engine:
    """The engine of the ``--scheduler`` / ``--workers`` options.

    No scheduler and one worker: `SerialEngine`; no scheduler and ``workers > 1``: a local
    Dask cluster of that many workers; ``"local"`` or an address: `DaskEngine`.

    Examples
    --------
    >>> from hybrid_casadi.runs import make_engine
    >>> make_engine(None, 1).name
    'serial'
    """
    if int(workers) < 1:
        raise ProblemError(f"--workers: {workers}: must be >= 1")
    if scheduler is None:
        if int(workers) == 1:
            return SerialEngine()
        scheduler = "local"
    return DaskEngine(scheduler, workers, timeout)
