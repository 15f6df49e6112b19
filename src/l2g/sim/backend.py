"""Where simulations run: one function, :func:`run_tasks`, maps tasks over a backend.

Every simulation of the study goes through it: :func:`l2g.sim.simulate_shapes` (the
evaluations, GPNet's no-NMS control, ``l2g simulate``) sends chunks of at most
``CHUNK`` grasps of one object, :func:`l2g.data.prepare.prepare_benchmark` one job per
object.  ``params.yaml``'s ``simulation.backend`` picks the backend:

* ``local`` (the default): this process for ``workers=1``, else a pool of ``workers``
  spawned processes.  Ray is never imported.
* ``ray``: each task is a Ray task on the cluster at ``address`` (``simulation.ray_address``),
  else at ``$RAY_ADDRESS``, else on a local Ray instance of ``workers`` CPUs that this
  process starts (and Ray stops when the process exits; :func:`shutdown` stops it
  sooner).  A Ray instance this process already joined is reused.  The state every
  task of a run shares (e.g. the objects' collision parts) is put into the object store
  once (``ray.put``) and set up once per worker process, not sent with every task.

Tasks are pure: the result of a task depends on the task alone (and the shared state),
never on the process, the order or what ran before, so every backend at any number of
workers gives the same results, and a task may run twice.  Ray retries a task whose
worker died (``MAX_RETRIES`` times); the caller receives each task's result exactly
once.  An exception raised by a task is not retried: it reaches the caller.
"""
from __future__ import annotations

import functools
import logging
import multiprocessing as mp
import os
import socket
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
import sys
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

BACKENDS = ("local", "ray")
MAX_RETRIES = 3        # attempts after a Ray worker's death, per task
IN_FLIGHT_PER_CPU = 4  # Ray tasks submitted ahead, per CPU of the cluster

# test hook (tests/test_sim_ray.py): the path of a marker file; the first Ray task that
# finds no file there creates it and kills its own worker process, as a crash would
_CRASH_ONCE: str | None = None

# per-worker state of a Ray worker process: the id of the shared object it set up last
_RAY_SHARED: str | None = None


class BackendError(ValueError):
    """A backend that cannot run (Ray missing, a cluster out of reach): one line, no traceback."""


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"unknown simulation backend {backend!r} (expected one of {', '.join(BACKENDS)})")
    return backend


def check_workers(workers: int) -> int:
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    return int(workers)


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence, *, workers: int = 1, backend: str = "local",
              address: str | None = None, initializer: Callable[[Any], None] | None = None,
              shared: Any = None, max_in_flight: int | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, fn(tasks[i]))`` for every task, in the order the tasks finish.

    ``fn`` and ``initializer`` must be module-level functions (pickled by name).
    ``initializer(shared)`` runs once in each process before its first task of this
    call (``initializer(None)`` after the last one when the tasks ran in this process);
    ``fn`` reads what it set up.  ``workers``: processes of the local pool, or CPUs of
    the local Ray instance when this call starts one (a cluster uses all its CPUs).
    ``max_in_flight``: Ray tasks submitted ahead (default ``IN_FLIGHT_PER_CPU`` per CPU).
    """
    backend, workers = check_backend(backend), check_workers(workers)
    if backend == "ray":
        yield from _run_ray(fn, tasks, workers, address, initializer, shared, max_in_flight)
    elif workers == 1 or len(tasks) <= 1:
        if initializer is not None:
            initializer(shared)
        try:
            for i, task in enumerate(tasks):
                yield i, fn(task)
        finally:
            if initializer is not None:
                initializer(None)
    else:
        yield from _run_pool(fn, tasks, workers, initializer, shared)


def _run_pool(fn, tasks, workers, initializer, shared):
    """The local pool: spawned processes; a worker that dies (killed, out of memory)
    stops the run with one line instead of leaving it waiting for its result."""
    with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=mp.get_context("spawn"),
                             initializer=initializer, initargs=(shared,) if initializer is not None else ()) as pool:
        futures = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BrokenProcessPool:
            raise BackendError("a local simulation worker process died (killed, or out of memory?); "
                               "rerun, with fewer workers if memory is short") from None
        finally:                   # a caller that stops early (or an error) cancels the rest
            for future in futures:
                future.cancel()


# --------------------------------------------------------------------------- ray
def import_ray():
    """The ``ray`` module, or a one-line :class:`BackendError` naming the fix."""
    try:
        import ray
    except ImportError as exc:
        raise BackendError(f"simulation.backend is 'ray' but Ray cannot be imported ({exc}); "
                           "install it: pip install -r requirements.txt") from None
    return ray


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast, in one line, where nothing listens at a ``host:port`` address (Ray
    itself would retry for a minute and end in a long traceback)."""
    if address in ("auto", "local"):
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise BackendError(f"Ray address {address!r} should be host:port, ray://host:port or auto")
    try:
        socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as exc:
        raise BackendError(f"no Ray cluster reachable at {address!r} ({exc.strerror or exc}); start one with "
                           "`ray start --head`, or set simulation.ray_address / RAY_ADDRESS to its address") from None


def connect(workers: int = 1, address: str | None = None):
    """The ``ray`` module, initialised: reuses this process' Ray (whatever its address),
    else joins the cluster at ``address`` or ``$RAY_ADDRESS`` (sending it this l2g
    package as the job's ``py_modules``), else starts a local instance of ``workers``
    CPUs, kept until this process exits or :func:`shutdown` (a second run in the same
    process, e.g. an evaluation's no-NMS control, skips the start-up)."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    address = address or os.environ.get("RAY_ADDRESS") or None
    common = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    try:
        if address:
            _check_reachable(address)
            # l2g's own code travels with the job (the nodes need requirements.txt's
            # packages, not this checkout): every node runs the driver's code
            package = str(Path(__file__).resolve().parents[1])
            ray.init(address=address, runtime_env={"py_modules": [package], "excludes": ["__pycache__", "*.pyc"]},
                     **common)
        else:
            ray.init(num_cpus=check_workers(workers), **common)
    except BackendError:
        raise
    except Exception as exc:  # ConnectionError, RuntimeError, ... : one line
        try:
            ray.shutdown()     # no half-started processes left behind
        except Exception:
            pass
        where = f"the Ray cluster at {address!r}" if address else "a local Ray instance"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BackendError(f"cannot start or join {where}: {first}") from None
    return ray


def shutdown() -> None:
    """Leave Ray: a local instance this process started stops, a joined cluster runs on."""
    if "ray" in sys.modules:
        import ray
        if ray.is_initialized():
            ray.shutdown()


def _crash_once(marker: str) -> None:
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os._exit(1)  # the worker process dies in its task (before the simulation starts), as a killed one would


def _ray_task(fn, initializer, shared_box, task, crash_marker):
    """One task in a Ray worker: set the shared state up once per worker (the object's
    id is the key: a later run's state replaces it), then run ``fn``."""
    global _RAY_SHARED
    if crash_marker is not None:
        _crash_once(crash_marker)
    if initializer is not None:
        ref = shared_box[0]   # in a list: Ray hands nested references over unresolved
        if _RAY_SHARED != ref.hex():
            import ray
            initializer(ray.get(ref))
            _RAY_SHARED = ref.hex()
    return fn(task)


@functools.cache
def _remote(ray_module):
    return ray_module.remote(max_retries=MAX_RETRIES, retry_exceptions=False)(_ray_task)


def _run_ray(fn, tasks, workers, address, initializer, shared, max_in_flight):
    if not tasks:
        return
    ray = connect(workers, address)
    cpus = int(ray.cluster_resources().get("CPU", 0))
    if cpus < 1:     # its tasks would wait for a CPU forever, in silence
        raise BackendError("the Ray cluster has no CPUs to run simulations on (a head started with "
                           "--num-cpus 0 and no worker joined yet?): `ray start --address=HEAD:6379` on a machine")
    remote = _remote(ray)
    shared_box = [ray.put(shared)] if initializer is not None else None
    if max_in_flight is None:
        max_in_flight = IN_FLIGHT_PER_CPU * cpus
    pending: dict = {}
    todo = iter(enumerate(tasks))

    def submit(n):
        for i, task in todo:
            pending[remote.remote(fn, initializer, shared_box, task, _CRASH_ONCE)] = i
            if len(pending) >= n:
                return

    try:
        submit(max(1, max_in_flight))
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                yield i, _get(ray, ref)
            submit(max(1, max_in_flight))
    finally:
        for ref in pending:       # a caller that stops early (or an error) cancels the rest
            ray.cancel(ref, force=False)
        pending.clear()


def _get(ray, ref):
    """A task's result; a task's own exception comes through as itself (Ray's error is an
    instance of it, e.g. a ValueError); Ray's own failures (a task whose worker died on
    every attempt, a lost object, out of memory, a node that cannot set up the job's
    environment), in one line."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError:
        raise
    except ray.exceptions.RayError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BackendError(f"a simulation task failed on the Ray cluster ({type(exc).__name__}; a task whose "
                           f"worker died is retried {MAX_RETRIES} times): {first}") from None
