"""Batched SUMO Traffic Junctions: one SUMO (libsumo) per worker process.

libsumo runs one simulation per process, so a batch of B envs runs B worker
processes, each holding one :class:`~imanet_sumo.sumo_junction.JunctionPhysics`.
Only the physics lives in the workers; slots, arrivals, rewards, metrics and
observations stay in the parent's batch core (the grid code), so env b of a
batch equals a single env seeded ``s + b``.

Why workers and not several copies of the network in one simulation: measured
by ``benchmarks/sumo_throughput.py`` (see its output): the SUMO step of a single
simulation grows with the vehicles and network copies it holds, while workers
step their simulations in parallel on separate cores and keep each env's
collisions and seeds independent by construction.

Each command goes to every worker first and the answers are collected after, so
the B simulations step concurrently. A worker that dies (a segfault in SUMO, a
kill) is noticed by its closed pipe or its exit code, never waited on forever:
the call raises :class:`~imanet_sumo.sumo_sim.SumoCrashError` and the next reset
starts a fresh worker.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import traceback
import weakref
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from imanet_sumo.sumo_sim import SumoCrashError, SumoError, SumoInstanceError, SumoStartError

# Exceptions a worker may send back, re-raised in the parent as the same type.
_ERRORS = {cls.__name__: cls for cls in (ValueError, FileNotFoundError, SumoError, SumoStartError,
                                         SumoInstanceError, SumoCrashError)}
_POLL_S = 1.0  # how often a waiting parent checks that the worker is still alive


def _worker_main(conn: Connection) -> None:
    """Serve commands for one env's physics until told to close."""
    from imanet_sumo.sumo_junction import JunctionPhysics

    physics = JunctionPhysics(conn.recv())
    try:
        while True:
            try:
                cmd, args = conn.recv()
            except EOFError:  # the parent went away
                return
            if cmd == "close":
                conn.send(("ok", None))
                return
            try:
                result = getattr(physics, cmd)(*args)
            except Exception as err:  # noqa: BLE001 - sent back to the parent to raise there
                conn.send(("error", (type(err).__name__, str(err), traceback.format_exc())))
            else:
                conn.send(("ok", result))
    finally:
        physics.close()


class _Worker:
    """One worker process (``python -m imanet_sumo.sumo_workers``) and its socket.

    A plain subprocess rather than ``multiprocessing``: spawn would re-import the
    caller's ``__main__`` in every worker (breaking scripts without a main guard)
    and fork would copy a parent that may hold threads or libsumo.
    """

    def __init__(self, spec, index: int):
        self.index = index
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])  # importable even when not installed
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
        self.process = subprocess.Popen(
            [sys.executable, "-m", "imanet_sumo.sumo_workers", str(theirs.fileno())],
            pass_fds=[theirs.fileno()], env=env, stdin=subprocess.DEVNULL,
        )
        theirs.close()
        self.conn = Connection(ours.detach())
        self.dead = False
        self.conn.send(spec)

    def alive(self) -> bool:
        return self.process.poll() is None

    def send(self, cmd: str, *args: Any) -> None:
        try:
            self.conn.send((cmd, args))
        except (BrokenPipeError, OSError) as err:
            self.dead = True
            raise SumoCrashError(self._death(f"could not send {cmd!r}: {err}")) from err

    def recv(self, cmd: str):
        while not self.conn.poll(_POLL_S):
            if not self.alive():
                self.dead = True
                raise SumoCrashError(self._death(f"died during {cmd!r}"))
        try:
            status, payload = self.conn.recv()
        except (EOFError, OSError) as err:
            self.dead = True
            raise SumoCrashError(self._death(f"died during {cmd!r}")) from err
        if status == "ok":
            return payload
        name, message, tb = payload
        if name == "SumoCrashError":
            self.dead = True  # its simulation is gone: a fresh worker on the next reset
        raise _ERRORS.get(name, SumoError)(message if name in _ERRORS else f"{name}: {message}\n{tb}")

    def _death(self, what: str) -> str:
        try:
            code = self.process.wait(timeout=0.5)
        except subprocess.TimeoutExpired:
            code = None
        how = "still running" if code is None else f"exit code {code}" if code >= 0 else f"signal {-code}"
        return f"SUMO worker {self.index} {what} ({how}); it is restarted on the next reset"

    def close(self, timeout: float = 5.0) -> None:
        if not self.dead and self.alive():
            try:
                self.conn.send(("close", ()))
                if self.conn.poll(timeout):
                    self.conn.recv()
            except (BrokenPipeError, EOFError, OSError):
                pass
        try:
            self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=timeout)
        self.conn.close()


def _close_all(workers: list[_Worker]) -> None:
    for w in workers:
        try:
            w.close()
        except Exception:  # noqa: BLE001 - best effort at exit
            pass


class WorkerBatch:
    """B envs' SUMO physics, one worker process each (same interface as ``LocalBatch``).

    Args:
        spec: the :class:`~imanet_sumo.sumo_junction.PhysicsSpec` every worker runs.
        num_envs: B.
    """

    def __init__(self, spec, num_envs: int):
        self.spec = spec
        self.workers = [_Worker(spec, b) for b in range(num_envs)]
        self._finalizer = weakref.finalize(self, _close_all, self.workers)

    def _all(self, cmd: str, per_worker_args: list[tuple]) -> list[Any]:
        """Send ``cmd`` to the workers with args, then gather every answer in order."""
        first_error = None
        sent = []
        for w, args in zip(self.workers, per_worker_args):
            if args is None:
                continue
            try:
                w.send(cmd, *args)
                sent.append(w)
            except SumoCrashError as err:
                first_error = first_error or err
        results = {}
        for w in sent:  # collect every answer, even after an error, to keep the pipes in step
            try:
                results[w.index] = w.recv(cmd)
            except Exception as err:  # noqa: BLE001 - re-raised below
                first_error = first_error or err
        if first_error is not None:
            raise first_error
        return [results.get(w.index) for w in self.workers]

    def reset(self, seeds: list[int | None], episode: np.ndarray) -> None:
        for b, w in enumerate(self.workers):
            if w.dead or not w.alive():
                w.close(timeout=1.0)
                self.workers[b] = _Worker(self.spec, b)
        self._finalizer.detach()
        self._finalizer = weakref.finalize(self, _close_all, self.workers)
        self._all("reset", [(seed, int(ep)) for seed, ep in zip(seeds, episode)])

    def enter(self, per_env: dict[int, tuple[list[int], list[int]]], step: np.ndarray) -> dict[int, list[dict]]:
        args = [None] * len(self.workers)
        for b, (slots, routes) in per_env.items():
            args[b] = (slots, routes, int(step[b]))
        results = self._all("enter", args)
        return {b: results[b] for b in per_env}

    def move(self, forward: np.ndarray, running: np.ndarray, step: np.ndarray):
        args = [(forward[b], int(step[b])) if running[b] else None for b in range(len(self.workers))]
        results = self._all("move", args)
        progress = np.zeros(forward.shape, dtype=np.int64)
        d = np.zeros(forward.shape, dtype=np.int64)
        events: list[list[dict]] = [[] for _ in self.workers]
        for b, res in enumerate(results):
            if res is not None:
                progress[b], d[b], events[b] = res
        return progress, d, events

    def close(self) -> None:
        self._finalizer()


if __name__ == "__main__":
    _worker_main(Connection(int(sys.argv[1])))
