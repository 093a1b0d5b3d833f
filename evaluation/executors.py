"""Where the runner's jobs run: in this process, on a local process pool, or on Ray.

An executor takes one function and a list of argument tuples and yields each job's
outcome as it finishes (in completion order, not submission order), so the runner can
store every finished job at once and lose none to a later crash:

- :class:`LocalExecutor` with ``workers=1`` runs the jobs one after the other in this
  process; with more it runs them on a :class:`concurrent.futures.ProcessPoolExecutor`
  of spawned processes (the project's one pool policy, :func:`push_envs.processes.pool_context`);
- :class:`RayExecutor` runs them as Ray tasks, one CPU each, on the cluster at
  ``address`` or on a local ``ray.init()``; the datasets are put into Ray's object store
  once and shared by every job, so the cluster needs no shared file system.

Each also moves a job's pushes to where it runs (:meth:`Executor.ship`): the datasets
themselves in this process, their files and indices to a pool worker (read once per
process, :class:`evaluation.jobs.DataSlice`), object-store references to a Ray task.

A job that raises yields its exception with the traceback text; the others go on. A job
whose pool worker dies (killed, or out of memory: the whole pool breaks then) yields a
``WorkerDied`` error naming the exit code: the jobs that were running beside it are run
again, each alone, which finds the one that died, and the rest on a fresh pool; on Ray a
task whose worker or node is lost runs once more and then fails the same way. Given
``on_phase``, ``run`` also passes on what each running job says it is doing
(:func:`evaluation.progress.phase`), in this process, as it happens.
:func:`make_executor` builds one by name (``"local"`` or ``"ray"``).
"""

from __future__ import annotations

import concurrent.futures
import os
import sys
import time
import traceback
from collections.abc import Callable, Generator, Iterator, Sequence
from typing import Any, NamedTuple, Protocol

from evaluation import progress
from evaluation.data import BlockData
from evaluation.jobs import DataSlice
from push_envs.processes import pool_context

__all__ = [
    "EXECUTORS",
    "Executor",
    "LocalExecutor",
    "Outcome",
    "RayExecutor",
    "make_executor",
    "single_thread",
]

EXECUTORS = ("local", "ray")
"""The names :func:`make_executor` takes."""


class Outcome(NamedTuple):
    """One finished job.

    Attributes:
        position: the job's position in the list given to ``run``.
        value: what the function returned (``None`` if it raised).
        error: the exception it raised, or ``None``.
        trace: the formatted traceback of ``error`` (``""`` without one).
    """

    position: int
    value: Any
    error: BaseException | None
    trace: str


class Executor(Protocol):
    """What the runner needs of an executor."""

    name: str

    def ship(
        self, data: BlockData, train: tuple[int, ...], test: tuple[int, ...]
    ) -> tuple[Any, Any]:
        """Pushes ``train`` of ``data.train`` and ``test`` of ``data.test``, as jobs take them."""
        ...

    def run(
        self,
        fn: Callable[..., Any],
        jobs: Sequence[tuple[Any, ...]],
        on_phase: progress.Sink | None = None,
    ) -> Iterator[Outcome]:
        """Yield the outcome of ``fn(*job)`` for every job as it finishes."""
        ...


def single_thread() -> None:
    """One numba thread in this process: a job of a pool (the pool uses the cores).

    Before numba is imported this sets ``NUMBA_NUM_THREADS``; after, it calls
    ``numba.set_num_threads`` (numba refuses a changed variable once its threads run).
    """
    if "numba" not in sys.modules:
        os.environ["NUMBA_NUM_THREADS"] = "1"
        return
    import numba

    numba.set_num_threads(1)


#: Seconds between looks at the phase queue while jobs run.
_POLL = 0.5

# A pool worker's end of the queue its phases go to (set by ``_pool_worker_init``).
_phase_queue: Any = None


def _guarded(
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    position: int = -1,
    sink: progress.Sink | None = None,
) -> tuple[Any, str | None]:
    """``fn(*args)``, or its traceback text (an exception may not survive pickling)."""
    with progress.reporting(position, sink):
        try:
            return fn(*args), None
        except Exception:
            return None, traceback.format_exc()


def _pool_worker_init(queue: Any) -> None:
    """A pool worker starts: one numba thread, and the queue its jobs' phases go to."""
    global _phase_queue
    single_thread()
    _phase_queue = queue


def _pooled(position: int, fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, str | None]:
    """A pool worker's job: a start mark and its phases go to the parent through the queue."""
    queue = _phase_queue
    queue.put((position, None))
    return _guarded(fn, args, position, lambda pos, name: queue.put((pos, name)))


class LocalExecutor:
    """Jobs in this process (``workers=1``) or on a pool of ``workers`` spawned processes."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        """Args: workers: processes (``1``: this process, no pool)."""
        if int(workers) < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = int(workers)

    def ship(
        self, data: BlockData, train: tuple[int, ...], test: tuple[int, ...]
    ) -> tuple[Any, Any]:
        """The datasets in this process; their files and indices for a pool worker."""
        if self.workers == 1:
            return data.train.subset(list(train)), data.test.subset(list(test))
        return _slice(data.train_files, train), _slice(data.test_files, test)

    def run(
        self,
        fn: Callable[..., Any],
        jobs: Sequence[tuple[Any, ...]],
        on_phase: progress.Sink | None = None,
    ) -> Iterator[Outcome]:
        """Yield the outcome of ``fn(*job)`` for every job as it finishes.

        ``fn`` must be a module-level function and the jobs' arguments picklable when
        ``workers > 1``. ``on_phase(position, name)`` is called here for every phase a
        job begins, before that job's outcome is yielded.
        """
        if self.workers == 1 or len(jobs) <= 1:
            for index, job in enumerate(jobs):
                yield _outcome(index, *_guarded(fn, job, index, on_phase))
            return
        context = pool_context()
        # the workers' phases, and a mark as each job starts (to know which were running)
        queue = context.SimpleQueue()
        remaining = dict(enumerate(jobs))
        suspects: list[int] = []  # running when a worker died: each reruns alone
        while remaining:
            alone = bool(suspects)
            batch = [suspects.pop(0)] if alone else list(remaining)
            started: set[int] = set()
            pool_run = self._pool(fn, {i: remaining[i] for i in batch}, context, queue)
            death = yield from self._drained(pool_run, started, on_phase, remaining)
            if death is None:
                continue
            running = [i for i in batch if i in remaining and i in started]
            if alone or not running:  # the job that was alone, or nothing ran: it is that
                for i in running or [i for i in batch if i in remaining]:
                    del remaining[i]
                    yield _outcome(i, None, death)
            else:
                suspects += running

    def _drained(
        self,
        pool_run: Generator[Outcome | tuple[int, str | None], None, str | None],
        started: set[int],
        on_phase: progress.Sink | None,
        remaining: dict[int, tuple[Any, ...]],
    ) -> Generator[Outcome, None, str | None]:
        """Outcomes of ``pool_run``, its phases passed on; returns why its pool died, or ``None``."""
        try:
            while True:
                item = next(pool_run)
                if isinstance(item, Outcome):
                    remaining.pop(item.position, None)
                    yield item
                else:
                    position, name = item
                    if name is None:
                        started.add(position)
                    elif on_phase is not None:
                        on_phase(position, name)
        except StopIteration as stop:
            return stop.value  # the generator's return: why its pool died, or None
        finally:
            pool_run.close()  # a consumer that stops early stops the pool now

    def _pool(
        self,
        fn: Callable[..., Any],
        batch: dict[int, tuple[Any, ...]],
        context: Any,
        queue: Any,
    ) -> Generator[Outcome | tuple[int, str | None], None, str | None]:
        """One pool over ``batch``: outcomes and the workers' messages; returns why it died."""

        def messages() -> Iterator[tuple[int, str | None]]:
            while not queue.empty():
                yield queue.get()

        with concurrent.futures.ProcessPoolExecutor(
            max_workers=min(self.workers, len(batch)),
            mp_context=context,
            initializer=_pool_worker_init,
            initargs=(queue,),
        ) as pool:
            futures = {pool.submit(_pooled, i, fn, job): i for i, job in batch.items()}
            processes: dict[int, Any] = {}  # every worker seen, for its exit code
            waiting = set(futures)
            try:
                while waiting:
                    processes.update(getattr(pool, "_processes", None) or {})
                    done, waiting = concurrent.futures.wait(
                        waiting, timeout=_POLL, return_when=concurrent.futures.FIRST_COMPLETED
                    )
                    yield from messages()  # a job's phases are in before its result is back
                    for future in done:
                        try:
                            result = future.result()
                        except concurrent.futures.process.BrokenProcessPool:
                            yield from messages()
                            return _death(list(processes.values()))
                        yield _outcome(futures[future], *result)
            except BaseException:  # Ctrl-C, SIGTERM or a broken pool: drop every job
                for future in futures:
                    future.cancel()
                _terminate_workers(pool)
                raise
        return None


def _death(processes: Sequence[Any]) -> str:
    """Why a pool broke: the exit code of the worker process that died."""
    codes: list[int] = []
    deadline = time.monotonic() + 10
    while not codes and time.monotonic() < deadline:
        for p in processes:
            p.join(timeout=1)  # its exit code is set once it is reaped
        # the pool's own thread may be reaping it at the same moment: it reads None until
        # that thread has set the code, so look again
        codes = [p.exitcode for p in processes if p.exitcode not in (None, 0)]
        if not codes:
            time.sleep(0.1)
    # the others are terminated (-15) by the pool once one dies on its own
    code = next((c for c in codes if c != -15), codes[0] if codes else None)
    cause = (
        ", SIGKILL: killed from outside, or by the kernel for lack of memory" if code == -9 else ""
    )
    return f"WorkerDied: its worker process died (exit code {code}{cause}); the job did not finish"


def _terminate_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Stop ``pool``'s processes now, not after their running jobs (minutes, for the engine)."""
    # the executor has no public way to do this before Python 3.14's terminate_workers()
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


class RayExecutor:
    """Jobs as Ray tasks of one CPU each, on the cluster at ``address`` or a local one."""

    name = "ray"

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None) -> None:
        """Connect to Ray (a cluster at ``address``, else a local ``ray.init()``).

        Args:
            address: a Ray cluster address (``"auto"``, ``"ray://host:10001"``, ...);
                ``None`` starts a local Ray on this machine.
            num_cpus: CPUs of a local Ray (``None``: all); ignored with ``address``.

        Raises:
            ImportError: when Ray is not installed, saying how to install it.
        """
        try:
            import ray
        except ImportError as err:
            raise ImportError(
                "the Ray executor needs Ray: pip install 'push-forward-models[ray]'"
            ) from err
        self._ray = ray
        self._refs: dict[tuple[Any, ...], tuple[Any, Any]] = {}
        if not ray.is_initialized():
            if address is None:
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)

    def put(self, value: Any) -> Any:
        """``value`` in Ray's object store (a reference any job may take as an argument)."""
        return self._ray.put(value)

    def ship(
        self, data: BlockData, train: tuple[int, ...], test: tuple[int, ...]
    ) -> tuple[Any, Any]:
        """References into the object store, put once and shared by every job of the same pushes."""
        key = (data.train_files, data.test_files, train, test)
        if key not in self._refs:
            self._refs[key] = (
                self.put(data.train.subset(list(train))),
                self.put(data.test.subset(list(test))),
            )
        return self._refs[key]

    def run(
        self,
        fn: Callable[..., Any],
        jobs: Sequence[tuple[Any, ...]],
        on_phase: progress.Sink | None = None,
    ) -> Iterator[Outcome]:
        """Yield the outcome of ``fn(*job)`` for every job as it finishes.

        An argument that is a reference from :meth:`put` reaches ``fn`` as its value.
        ``on_phase`` as for :meth:`LocalExecutor.run` (the phases travel through a Ray
        queue, so they reach this process from any node of the cluster).
        """
        ray = self._ray
        from ray.util.queue import Queue

        queue = None if on_phase is None else Queue(actor_options={"num_cpus": 0})

        def drain() -> None:
            if queue is not None and on_phase is not None and queue.qsize():
                for item in queue.get_nowait_batch(queue.qsize()):
                    on_phase(*item)

        # a task whose worker or node is lost runs once more, then counts as failed
        remote = ray.remote(num_cpus=1, max_retries=1)(_ray_job)
        pending = {remote.remote(i, queue, fn, *job): i for i, job in enumerate(jobs)}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1, timeout=_POLL)
                drain()  # a task's phases are in the queue before it returns
                for ref in done:
                    index = pending.pop(ref)
                    try:
                        value, trace = ray.get(ref)
                    except ray.exceptions.RayError as err:  # its worker or node died
                        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
                        trace = f"WorkerDied: {type(err).__name__}: {first}"
                        value = None
                    yield _outcome(index, value, trace)
        except BaseException:
            for ref in pending:
                ray.cancel(ref)
            raise
        finally:
            if queue is not None:
                queue.shutdown()


def _ray_job(
    position: int, queue: Any, fn: Callable[..., Any], *args: Any
) -> tuple[Any, str | None]:
    """A Ray task: one numba thread (Ray gives each task one CPU), then ``fn(*args)``."""
    single_thread()
    sink = None if queue is None else lambda pos, name: queue.put_nowait((pos, name))
    return _guarded(fn, args, position, sink)


class _JobError(RuntimeError):
    """A job's exception, carried as its traceback text across processes."""


def _outcome(index: int, value: Any, trace: str | None) -> Outcome:
    if trace is None:
        return Outcome(index, value, None, "")
    last = trace.strip().splitlines()[-1] if trace.strip() else "error"
    return Outcome(index, None, _JobError(last), trace)


def _slice(files: Sequence[tuple[str, int, int]], indices: tuple[int, ...]) -> DataSlice:
    """Pushes ``indices`` of the files ``(path, start, stop)`` (their pushes start..stop-1), joined."""
    return DataSlice(tuple(f for f, *_ in files), tuple((a, b) for _, a, b in files), indices)


def make_executor(name: str = "local", *, workers: int = 1, address: str | None = None) -> Executor:
    """The executor ``name`` (:data:`EXECUTORS`).

    Args:
        name: ``"local"`` (a process pool of ``workers``) or ``"ray"``.
        workers: processes of the local pool; the CPUs of a local Ray.
        address: the Ray cluster's address (``"ray"`` only; ``None``: a local Ray).

    Raises:
        ValueError: for an unknown name, or an address given to the local executor.
    """
    if name == "local":
        if address is not None:
            raise ValueError("--address is for the Ray executor; add --executor ray")
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(address, num_cpus=None if address else workers)
    raise ValueError(f"unknown executor {name!r}; valid: {list(EXECUTORS)}")
