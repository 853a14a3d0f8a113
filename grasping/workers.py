"""Jobs in worker processes that outlive their workers: one job in flight per process, a death
charged to exactly the job it was running.

Why not `multiprocessing.Pool` or `concurrent.futures.ProcessPoolExecutor`: a Pool whose worker
is killed waits forever for the lost task, and an executor marks itself broken and fails every
pending future at once, so it cannot say *which* job was running in the process that died. Here
each worker has its own pipe and holds one job at a time, so a death (its process sentinel ready
without a result on the pipe) is charged to that job, which is retried in a fresh worker until
`max_attempts` deaths and then answered by `on_death`; the other workers' jobs carry on.

Workers are spawned (no inherited simulator or torch state), run `init(*initargs)` once, then
`run(job)` per job, and exit when the driver is gone (`sim.lifetime.exit_with_parent`). `init`,
`run` and the jobs must pickle: module-level functions and plain data.
"""
from __future__ import annotations

import multiprocessing
import os
import time
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any, Callable, Hashable, Iterator, Sequence

from sim.lifetime import exit_with_parent


def _worker_main(conn: Connection, init: Callable[..., None], initargs: tuple, run: Callable[[Any], Any],
                 parent_pid: int) -> None:
    """A worker's life: jobs in over `conn`, results out, until None or the driver is gone."""
    exit_with_parent(parent_pid)
    init(*initargs)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            conn.send(run(job))
        except (BrokenPipeError, OSError):
            return


@dataclass
class _Worker:
    proc: BaseProcess
    conn: Connection
    job: Any = None


class _WorkerSet:
    """The worker processes, each replaced by a fresh one when it dies."""

    def __init__(self, count: int, init: Callable[..., None], initargs: tuple, run: Callable[[Any], Any]):
        self._ctx = multiprocessing.get_context("spawn")
        self._args = (init, initargs, run)
        self.workers = [self._start() for _ in range(count)]

    def _start(self) -> _Worker:
        ours, theirs = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker_main, args=(theirs, *self._args, os.getpid()), daemon=True)
        proc.start()
        theirs.close()
        return _Worker(proc, ours)

    def replace(self, w: _Worker) -> _Worker:
        w.conn.close()
        w.proc.join(timeout=5)
        fresh = self._start()
        self.workers[self.workers.index(w)] = fresh
        return fresh

    def close(self) -> None:
        for w in self.workers:
            try:
                w.conn.send(None)
            except OSError:
                pass
        deadline = time.monotonic() + 5
        for w in self.workers:
            w.proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.proc.is_alive():  # interrupted mid-job: nobody wants its result any more
                w.proc.kill()
                w.proc.join()
            w.conn.close()


def death_note(deaths: int, exitcode: int | None) -> str:
    """What `on_death` is told: how often the job's worker died, and how the last one ended."""
    how = f"signal {-exitcode}" if exitcode is not None and exitcode < 0 else f"exit code {exitcode}"
    return f"the worker process died {deaths} times running this job (last: {how})"


def map_in_workers(jobs: Sequence[Hashable], workers: int, init: Callable[..., None], initargs: tuple,
                   run: Callable[[Any], Any], on_death: Callable[[Any, str], Any],
                   max_attempts: int = 2) -> Iterator[Any]:
    """Yield `run(job)` for every job, in the order they finish, from `workers` processes.

    Args:
        jobs: the work (hashable: deaths are counted per job).
        workers: processes to run at once (fewer when there are fewer jobs).
        init, initargs: each worker calls `init(*initargs)` before its first job.
        run: `job -> result`, called in a worker.
        on_death: `(job, note) -> result` for a job whose worker died `max_attempts` times
            (`note` from `death_note`); its result is yielded in place of `run`'s.
        max_attempts: deaths before a job is given up.
    """
    queue = deque(jobs)
    deaths: dict[Any, int] = {}
    pool = _WorkerSet(min(workers, len(queue)), init, initargs, run)

    def assign(w: _Worker) -> None:
        w.job = queue.popleft() if queue else None
        if w.job is not None:
            try:
                w.conn.send(w.job)
            except OSError:  # died already: its sentinel reports it on the next wait
                pass

    try:
        for w in pool.workers:
            assign(w)
        while True:
            busy = [w for w in pool.workers if w.job is not None]
            if not busy:
                return
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy]))
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                job, result, answered = w.job, None, False
                try:
                    if w.conn.poll():
                        result, answered = w.conn.recv(), True
                except (EOFError, OSError):
                    answered = False
                if answered:
                    yield result
                    if not w.proc.is_alive():  # died right after answering: not the next job's fault
                        w = pool.replace(w)
                    assign(w)
                    continue
                # No result and the process ended (or the pipe broke): the worker died on `job`.
                dead = w.proc
                deaths[job] = deaths.get(job, 0) + 1
                w = pool.replace(w)  # joins the dead one, so its exit code is known
                if deaths[job] < max_attempts:
                    queue.appendleft(job)
                else:
                    yield on_death(job, death_note(deaths[job], dead.exitcode))
                assign(w)
    finally:
        pool.close()


__all__ = ["map_in_workers", "death_note"]
