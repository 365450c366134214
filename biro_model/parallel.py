"""Where independent tasks run: in this process, in local worker processes, or on Ray.

One function, ``run_tasks(fn, tasks, backend)``, yields ``(index, result)`` for every task, for
every job that fans out (evaluation cells, demo-recording cells, MPC-tuning candidates, seed
studies). The results do not depend on the backend: every task is seeded on its own.

Ray (``pip install birodiff[ray]``): ``Backend(ray="local")`` starts a Ray instance on this
machine with ``workers`` CPUs; ``Backend(ray="ADDRESS")`` joins a running cluster (``ray start
--head`` on one machine, ``ray start --address=HEAD:6379`` on the others). ``fn`` goes to the
object store once (``ray.put``) and every task reads it from there; a task whose worker dies is
retried (``RETRIES`` times); a task that raises ends the job with an error naming the task,
never a silently missing result. Nothing assumes a shared filesystem: what a task reads must
travel inside ``fn`` or the task (see ``eval.controllers.by_value`` for checkpoints).
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from biro_model.atomic import atomic_path
from biro_model.errors import ConfigError

RETRIES = 2  # Ray: re-runs of a task whose worker process or node died


@dataclass(frozen=True)
class Backend:
    workers: int = 1  # local worker processes, or the CPUs of a local Ray instance
    ray: str | None = None  # None: no Ray; "local": a Ray instance here; else a cluster address
    start_method: str = "spawn"  # local processes: spawn (torch's and MuJoCo's threads do not survive fork)

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ConfigError(f"--workers: expected >= 1, found {self.workers}")

    @property
    def parallel(self) -> bool:
        return self.ray is not None or self.workers > 1

    def describe(self) -> str:
        if self.ray is None:
            return f"{self.workers} local process(es)" if self.workers > 1 else "this process"
        return f"Ray ({'a local instance, ' + str(self.workers) + ' CPUs' if self.ray == 'local' else self.ray})"


def threads_per_worker(parallel: int) -> int:
    """Torch threads for each of ``parallel`` processes sharing this machine's cores (at least 1)."""
    return max(1, (os.cpu_count() or 1) // max(parallel, 1))


def check_ray() -> None:
    """Fail before any work when Ray is asked for but not installed."""
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ConfigError("--ray: Ray is not installed (pip install 'birodiff[ray]')") from None


def _call(fn: Callable, task, initializer: Callable[[], None] | None):
    if initializer is not None:
        initializer()
    return fn(task)


@contextlib.contextmanager
def _single_threaded_children():
    """Spawned workers start with one BLAS/OpenMP thread each, as Ray's one-CPU tasks do: the workers
    fill the cores, and numpy's matrix products then sum in the same order on both backends (with
    two OpenBLAS threads a product differs in the last bits, and a closed-loop episode with it)."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    before = {name: os.environ.get(name) for name in names}
    os.environ.update(dict.fromkeys(names, "1"))
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def one_blas_thread():
    """A context in which numpy's BLAS runs one thread, as in every worker (`_single_threaded_children`,
    Ray's one-CPU tasks): a task run in the driver then sums its matrix products in the workers'
    order, and gives their results to the last bit (a closed-loop episode follows the last bit)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def run_tasks(
    fn: Callable,
    tasks: Sequence,
    backend: Backend,
    initializer: Callable[[], None] | None = None,
    ordered: bool = False,
) -> Iterator[tuple[int, Any]]:
    """``(k, fn(tasks[k]))`` for every task: as they finish, or in task order with ``ordered``.
    ``initializer`` runs in each worker (a local process once, a Ray task before its task)."""
    if backend.ray is not None:
        yield from _run_ray(fn, tasks, backend, initializer, ordered)
    elif backend.workers > 1 and len(tasks) > 1:
        yield from _run_local(fn, tasks, backend, initializer, ordered)
    else:
        for k, task in enumerate(tasks):
            yield k, fn(task)


def _run_local(fn, tasks, backend: Backend, initializer, ordered: bool):
    """Local worker processes. A worker that dies (a crash in an extension module, the OOM killer)
    ends the job with an error naming the task, where a ``multiprocessing.Pool`` would wait for its
    result forever; on the way out (an error, Ctrl-C) the tasks not started are cancelled."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context(backend.start_method)
    # The environment the workers start with, then the driver's again. Forked workers start with
    # the driver's heap frozen (gc.freeze): their collector never finalises an object of the
    # driver's (a destructor of another library's state, run in a copy it was not made for).
    with _single_threaded_children(), _frozen_heap(backend.start_method == "fork"):
        pool = ProcessPoolExecutor(min(backend.workers, len(tasks)), mp_context=context, initializer=initializer)
        futures = {pool.submit(fn, task): k for k, task in enumerate(tasks)}  # the workers start here
    try:
        for future in futures if ordered else as_completed(futures):
            k = futures[future]
            try:
                result = future.result()
            except BrokenProcessPool:
                raise RuntimeError(
                    f"a local worker process died (killed, or crashed in an extension module) before task {k} "
                    f"of {len(tasks)} finished; the job stopped there"
                ) from None
            yield k, result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def _frozen_heap(freeze: bool):
    """With ``freeze``: every object alive now moved out of the collector's reach (collected first),
    and back after the block."""
    import gc

    if freeze:
        gc.collect()
        gc.freeze()
    try:
        yield
    finally:
        if freeze:
            gc.unfreeze()


def _run_ray(fn, tasks, backend: Backend, initializer, ordered: bool):
    check_ray()
    import ray

    if not ray.is_initialized():  # one instance per process, reused by later calls, shut down at exit
        if backend.ray == "local":
            ray.init(
                num_cpus=backend.workers, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR
            )
        else:
            ray.init(address=backend.ray, log_to_driver=False, logging_level=logging.ERROR)
    remote = ray.remote(num_cpus=1, max_retries=RETRIES)(_call)
    fn_ref = ray.put(fn)  # once, not once per task
    pending = {remote.remote(fn_ref, task, initializer): k for k, task in enumerate(tasks)}
    try:
        if ordered:
            for ref, k in list(pending.items()):
                del pending[ref]
                yield k, _get(ray, ref, k)
            return
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ready[0])
            yield k, _get(ray, ready[0], k)
    finally:
        for ref in pending:  # a failed or interrupted job leaves no task running
            ray.cancel(ref, force=True)


def _get(ray, ref, k: int):
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:
        cause = error.cause if getattr(error, "cause", None) is not None else error
        if isinstance(cause, ConfigError):
            raise cause from None
        raise RuntimeError(f"task {k} failed on Ray: {type(cause).__name__}: {cause}") from cause
    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as error:
        raise RuntimeError(f"task {k} failed on Ray after {RETRIES} retries: {error}") from error


def materialise(name: str, data: bytes) -> Path:
    """A file sent by value (a checkpoint, a dataset) as a path on this machine: one copy per content
    under the temporary folder (``birodiff-by-value/<sha256>/<name>``), written aside and renamed,
    so the workers of one machine share it and a repeated job adds nothing."""
    import hashlib
    import tempfile

    digest = hashlib.sha256(data).hexdigest()
    path = Path(tempfile.gettempdir()) / "birodiff-by-value" / digest[:32] / name
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)
    return path
