"""Jobs as Ray tasks, on this machine or a cluster (the optional `ray` extra).

`map_in_ray(jobs, init, initargs, run, on_death, address)` is the Ray form of the local worker
pools (`grasping.workers.map_in_workers`, `sim.generate.map_shards`): each job is one Ray task
that calls `run(job)` in a Ray worker process, after `init(*initargs)` has run once in that
process (Ray reuses its workers, so a process builds its simulator or estimators once, not per
job). Ray retries a task whose worker process dies (`max_attempts` tries in all); a job that
dies every time is answered by `on_death(job, note)`, like the local pools. A Python exception
in `run` is the run's error: it is raised here, as itself.

Results arrive in the order the tasks finish; callers that write them (dataset shards, log
lines) key them by job, so the output does not depend on the backend or on the order.

`address`: None or "local" starts a Ray on this machine (all its cores, no dashboard); anything
else is a cluster's address (`ray start --head` prints it, e.g. "10.0.0.5:6379"; "auto" joins the
one this machine belongs to). Outputs are written by the workers: on a cluster, give an output
folder every node sees (a shared file system).
"""
from __future__ import annotations

import uuid
from typing import Any, Callable, Iterator, Sequence

# This process's readiness: the token of the `map_in_ray` call whose `init` ran here.
_initialized: dict[str, Any] = {"token": None}


def ray_module():
    """The `ray` package, or a one-line error saying how to get it."""
    try:
        import ray
    except ImportError:  # the optional extra is not installed
        raise ValueError('--ray needs Ray: pip install -e ".[ray]"') from None
    return ray


def connect(address: str | None = None) -> None:
    """Start or join Ray once per process (`address`: see the module docstring)."""
    ray = ray_module()
    if ray.is_initialized():
        return
    local = address in (None, "", "local")
    try:
        ray.init(address=None if local else address, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
    except ConnectionError as exc:
        raise ValueError(f"--ray {address}: no Ray cluster answers there ({exc}).") from None


def _run_task(token: str, init: Callable[..., None], initargs: tuple, run: Callable[[Any], Any], job: Any) -> Any:
    """One job in a Ray worker: the call's `init` first if this process has not run it."""
    if _initialized["token"] != token:
        init(*initargs)
        _initialized["token"] = token
    return run(job)


def map_in_ray(jobs: Sequence[Any], init: Callable[..., None], initargs: tuple, run: Callable[[Any], Any],
               on_death: Callable[[Any, str], Any] | None = None, address: str | None = None,
               max_attempts: int = 2) -> Iterator[Any]:
    """Yield `run(job)` for every job, in the order they finish, from Ray tasks.

    Args:
        jobs: the work; each must pickle, as must `init`, `initargs` and `run`.
        init, initargs: each Ray worker process calls `init(*initargs)` before its first job of
            this call.
        run: `job -> result`, called in a Ray worker.
        on_death: `(job, note) -> result` for a job whose worker died `max_attempts` times; its
            result is yielded in place of `run`'s (None: raise instead).
        address: the Ray to use (module docstring).
        max_attempts: tries of a job before its worker's deaths give it up.

    Raises:
        ValueError: Ray is not installed, or no cluster answers at `address`.
        RuntimeError: a job's worker died `max_attempts` times and there is no `on_death`.
        Exception: whatever `run` raised, as itself.
    """
    ray = ray_module()
    if max_attempts < 1:
        raise ValueError(f"max_attempts must be >= 1. Got {max_attempts}.")
    connect(address)
    task = ray.remote(max_retries=max_attempts - 1, retry_exceptions=False)(_run_task)
    token = uuid.uuid4().hex
    args = ray.put(initargs)
    pending = {task.remote(token, init, args, run, job): job for job in jobs}
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ref)
            try:
                yield ray.get(ref)
            except ray.exceptions.WorkerCrashedError:
                note = f"the Ray worker process died {max_attempts} times running this job"
                if on_death is None:
                    raise RuntimeError(note) from None
                yield on_death(job, note)
            except ray.exceptions.RayTaskError as exc:
                cause = getattr(exc, "cause", None)
                if isinstance(cause, BaseException):
                    raise cause from None
                raise
    finally:
        for ref in pending:  # abandoned (an error, or the caller stopped reading): stop them
            ray.cancel(ref, force=True)


__all__ = ["connect", "map_in_ray", "ray_module"]
