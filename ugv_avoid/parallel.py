"""Where independent jobs run: in this process, in local worker processes, or as Ray tasks on a cluster.

Every job here is a pure function of its input (a seeded benchmark episode, a DAgger field, a search
candidate), so which process runs it, and in which order, does not change its result: `map_jobs` returns the
results in input order whatever the backend, and `--backend ray` gives the same numbers as `--workers 1`.

A job function is a module-level function `fn(context, item) -> result`. `context` is what every job of a
batch shares (the controllers, the env settings; small): it travels with each job to a worker process, and
is stored once per batch in Ray's object store. `open_executor` keeps the worker processes (or the Ray
connection) open across batches, so a training run starts them once (the benchmark's episodes and then its
figures share one). Functions that keep state between
jobs in a worker (a built env, a loaded model) cache it in a module global keyed by a token in `context`
(see `ugv_avoid.benchmark.runner`).

| backend | runs jobs | needs |
|---|---|---|
| `local`, workers 1 | one after another in this process | - |
| `local`, workers N | in N spawned processes (multiprocessing); `map_jobs`: this one and N - 1 spawned | - |
| `ray` | as Ray tasks (1 CPU each) on the cluster at `address`, or on a local Ray started here | the `[ray]` extra |

torch runs with one thread in every process that runs jobs, this one included (one process per core
already uses the cores, and torch's own threads would only compete for them), and MKL on its
CPU-independent code path (`reproducible_torch`), so that a float32 policy's result does not depend on
which machine of a cluster ran it.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import sys
import threading
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from ugv_common.optional import MissingDependency, install_hint, is_installed

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Backend:
    """How to run jobs.

    Attributes:
        name: "local" (this process or local worker processes) or "ray".
        workers: local: processes (1 = this process). ray: the most tasks in flight at once (None: as many as
            the cluster has CPUs).
        address: ray: the cluster to join (`ray start --head` prints it; "auto" finds a running one); None
            starts a local Ray for the run. Must be None for the local backend.
    """

    name: str = "local"
    workers: int | None = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise ValueError(f"backend: unknown backend {self.name!r}; choose from {list(BACKENDS)}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers: must be >= 1, got {self.workers}")
        if self.address is not None and self.name != "ray":
            raise ValueError("address: only the ray backend joins a cluster (add --backend ray)")

    @property
    def in_process(self) -> bool:
        return self.name == "local" and (self.workers or 1) <= 1

    def describe(self) -> str:
        if self.name == "ray":
            cap = f", at most {self.workers} tasks at once" if self.workers else ""
            return f"Ray ({self.address or 'local'}{cap})"
        return f"{self.workers or 1} local process(es)"


def make_backend(name: str = "local", workers: int | None = None, address: str | None = None) -> Backend:
    """A checked Backend; `workers` None means 1 process locally and every CPU on Ray.

    Raises:
        ValueError: `<flag>: <why>` for a bad combination, or a missing ray extra.
    """
    backend = Backend(name, workers if workers is not None else (1 if name == "local" else None), address)
    if backend.name == "ray":
        try:
            check_ray_installed()
        except ValueError as err:
            raise ValueError(f"backend ray: {err}") from None
    return backend


# MKL's conditional numerical reproducibility: "COMPATIBLE" runs MKL's matrix kernels on the code path every
# x86-64 CPU has, so a float32 policy (PPO, SAC, ...) computes the same bits on an AMD and an Intel CPU, with
# or without AVX-512. Without it MKL picks a kernel per CPU, and the last bit of an action differs (measured:
# README "Reproducible across machines"). It is read at MKL's first call, so it is set before any work.
MKL_REPRODUCIBILITY = ("MKL_CBWR", "COMPATIBLE")
RAY_WORKER_NICENESS = ("RAY_worker_niceness", "0")


def reproducible_torch() -> None:
    """torch on one thread and MKL on its CPU-independent code path, in the calling process.

    MKL_CBWR is only set when the user has not set it; it takes effect if torch has done no matrix work in
    this process yet (every worker, and the benchmark's own process when it starts the benchmark).
    """
    os.environ.setdefault(*MKL_REPRODUCIBILITY)
    import torch

    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # inter-op threads can only be set before torch's first parallel work
        torch.set_num_interop_threads(1)


def check_ray_installed() -> None:
    """Raise MissingDependency (one line, with the install hint) when ray is missing, before any work starts."""
    if not is_installed("ray"):
        raise MissingDependency(install_hint("ray", "ray", "the ray backend"))


class Executor:
    """Runs batches of jobs on an opened backend (worker processes or a Ray connection, kept between batches)."""

    def __init__(self, backend: Backend, pool=None, ray_module=None, this_process_too: bool = False):
        self.backend, self._pool, self._ray = backend, pool, ray_module
        self._remote = None
        # This process runs jobs too, beside the pool's processes (`backend.workers` in all).
        self._this_process_too = this_process_too and pool is not None
        self._pool_processes = (backend.workers or 1) - self._this_process_too

    @property
    def parallelism(self) -> int:
        """How many jobs run at once: the local processes, or Ray's cap (default: every CPU of the cluster)."""
        if self._ray is not None:
            return self.backend.workers or max(1, int(self._ray.cluster_resources().get("CPU", 1)))
        return 1 if self._pool is None else self.backend.workers

    def map(self, fn: Callable[[Any, Any], Any], items: Sequence[Any], context: Any = None,
            on_result: Callable[[int, Any], None] | None = None, affinity: Callable[[Any], Any] | None = None) -> list[Any]:
        """`[fn(context, item) for item in items]` on the backend; results in the order of `items`.

        Args:
            fn: a module-level function (workers import it by name).
            items: the jobs' inputs (picklable for worker processes and Ray).
            context: shared by every job (picklable; Ray uses cloudpickle, so a lambda or a local class is
                fine there, while worker processes need objects importable by name).
            on_result: called in this process as each job finishes, with its index (for a progress bar).
            affinity: item -> key (called in this process only). Where this process runs jobs beside one
                pool process, each of the two, once free, takes the next job of its last job's key while one is left
                (`next_job`), so that what a job's process cached for that key (a field's plan) serves the
                next one there instead of being built again in the other. It changes where jobs run, never
                their results.
        """
        items = list(items)
        results: list[Any] = [None] * len(items)
        if self._ray is not None:
            finished = self._map_ray(fn, items, context)
        elif self._this_process_too:
            finished = self._map_here_and_in_pool(fn, items, context, affinity)
        elif self._pool is not None:
            finished = self._pool.imap_unordered(_call_in_process, [(i, fn, context, item) for i, item in enumerate(items)])
        else:
            finished = ((index, fn(context, item)) for index, item in enumerate(items))
        for index, result in finished:
            results[index] = result
            if on_result is not None:
                on_result(index, result)
        return results

    def _map_here_and_in_pool(self, fn, items, context, affinity=None) -> Iterator[tuple[int, Any]]:
        """(index, result) as jobs finish: this process and each pool process take the next job whenever free
        (`next_job`: this process and the pool each keep to their last job's `affinity` key)."""
        jobs = list(enumerate(items))
        if self._pool_processes > 1:
            affinity = None  # which of the pool's processes takes a job is the pool's choice: no side to keep to
        keys = [None if affinity is None else affinity(item) for item in items]
        last: dict[str, Any] = {}  # side ("here" or "pool") -> the key of the last job it took
        lock = threading.Lock()
        finished: queue.SimpleQueue = queue.SimpleQueue()  # (index, result) or the exception of a pool job

        def take(side: str = "here"):
            with lock:
                if not jobs:
                    return None
                job = jobs.pop(next_job([keys[index] for index, _ in jobs], last.get(side)) if affinity else 0)
                last[side] = keys[job[0]]
                return job

        def submit(_=None) -> None:  # a pool process is free (also the pool's callback: it runs in its result thread)
            job = take("pool")
            if job is not None:
                self._pool.apply_async(_call_in_process, ((job[0], fn, context, job[1]),), callback=done,
                                       error_callback=finished.put)

        def done(result) -> None:
            finished.put(result)
            submit()

        for _ in range(self._pool_processes):
            submit()
        pending = len(items)
        try:
            while pending:
                job = take()
                if job is not None:
                    pending -= 1
                    yield job[0], fn(context, job[1])
                while pending and (job is None or not finished.empty()):  # block only once this process has no job left
                    result = finished.get()
                    if isinstance(result, BaseException):
                        raise result
                    pending -= 1
                    yield result
        finally:
            with lock:  # a batch given up (an error, a stop): the pool's callbacks start nothing more of it
                jobs.clear()

    def _ray_remote(self):
        if self._remote is None:
            self._remote = self._ray.remote(num_cpus=1, max_retries=0)(_ray_job)
        return self._remote

    def _map_ray(self, fn, items, context) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        remote = self._ray_remote()
        context_ref = ray.put(context)
        limit = self.parallelism
        pending: dict[Any, int] = {}
        queue = iter(enumerate(items))

        def submit() -> None:
            for index, item in queue:
                pending[remote.remote(fn, context_ref, item)] = index
                return

        try:
            for _ in range(limit):
                submit()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    index = pending.pop(ref)
                    yield index, ray.get(ref)
                    submit()
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


@contextlib.contextmanager
def open_executor(backend: Backend = Backend(), this_process_too: bool = False) -> Iterator[Executor]:
    """An Executor for `backend`, open for the block: worker processes are started once, a local Ray once.

    this_process_too: locally, this process runs jobs as well, beside `workers - 1` worker processes.
    """
    if backend.name == "ray":
        with ray_session(backend.address) as ray:
            yield Executor(backend, ray_module=ray)
        return
    processes = (backend.workers or 1) - this_process_too
    if backend.in_process or processes < 1:
        reproducible_torch()
        yield Executor(backend)
        return
    os.environ.setdefault(*MKL_REPRODUCIBILITY)  # in the workers' environment from their start
    # spawn, not fork: forking a process that has started torch's threads can deadlock.
    pool = multiprocessing.get_context("spawn").Pool(processes, initializer=init_worker_process, initargs=(list(sys.path),))
    try:
        reproducible_torch()  # after the spawn: this process imports torch while the workers import everything
        yield Executor(backend, pool=pool, this_process_too=this_process_too)
    finally:
        pool.terminate()
        pool.join()


def map_jobs(fn: Callable[[Any, Any], Any], items: Sequence[Any], context: Any = None, backend: Backend = Backend(),
             on_result: Callable[[int, Any], None] | None = None, affinity: Callable[[Any], Any] | None = None) -> list[Any]:
    """One batch of jobs on a backend opened for it (`Executor.map`); no worker is started for one job or none.

    Locally this process is one of the `workers`: it starts on the jobs at once, with what it has already
    imported and built, while the `workers - 1` spawned processes start (seconds of imports each), and it
    does not sit idle until they finish.
    """
    items = list(items)
    with open_executor(for_jobs(backend, len(items)), this_process_too=True) as executor:
        return executor.map(fn, items, context, on_result, affinity)


def next_job(keys: Sequence[Any], last_key: Any = None) -> int:
    """The position, among the jobs left (in their order, by their affinity `keys`), of the one a free process
    takes next: the first of its last job's key, else the first."""
    if last_key is not None:
        for position, key in enumerate(keys):
            if key == last_key:
                return position
    return 0


def for_jobs(backend: Backend, jobs: int) -> Backend:
    """`backend` with no more local processes than `jobs` (no worker is started for one job or none)."""
    if backend.name != "local":
        return backend
    return Backend("local", max(1, min(backend.workers or 1, jobs)))


# --------------------------------------------------------------------------------------------- processes
def init_worker_process(path: list[str]) -> None:
    """A spawned worker's setup (the pool's, and `ugv_avoid.sharded_vec_env`'s): `path` is the parent's sys.path."""
    import signal

    # Ctrl-C is the parent's to handle (it stops the pool); a worker would only print a traceback of its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The parent's import path: a user's controller module next to the command works in the workers too.
    sys.path[:] = path
    reproducible_torch()


def _call_in_process(job: tuple[int, Callable, Any, Any]) -> tuple[int, Any]:
    index, fn, context, item = job
    return index, fn(context, item)


# --------------------------------------------------------------------------------------------- Ray
@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None):
    """Ray, connected for the duration: joins `address` (or a local Ray started here, with `num_cpus`), or
    reuses the session that is already connected (left open then; one started here is shut down after)."""
    check_ray_installed()
    import ray

    if ray.is_initialized():
        yield ray
        return
    if address:
        ray.init(address=address, include_dashboard=False, configure_logging=False)
    else:
        # A local Ray's workers inherit this environment: with this process's import path in it, a user's
        # controller module next to the command is found by name (a runtime_env would cost seconds per start).
        # On a cluster every node installs the same packages instead (README "Scale out on Ray").
        os.environ.setdefault(*MKL_REPRODUCIBILITY)
        # Ray starts its workers 15 steps nicer than itself: on a busy machine they then starve behind every
        # other process (measured: 3% of a core each). The workers are the run here, so they keep its priority.
        os.environ.setdefault(*RAY_WORKER_NICENESS)
        saved = os.environ.get("PYTHONPATH")
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        try:
            ray.init(num_cpus=num_cpus, include_dashboard=False, configure_logging=False)
        finally:
            if saved is None:
                os.environ.pop("PYTHONPATH")
            else:
                os.environ["PYTHONPATH"] = saved
    try:
        yield ray
    finally:
        ray.shutdown()


def _ray_job(fn, context, item):
    reproducible_torch()
    return fn(context, item)
