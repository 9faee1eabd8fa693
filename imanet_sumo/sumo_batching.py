"""Batches of SUMO Traffic Junction physics behind one small interface.

A batch of B envs' physics (:class:`imanet_sumo.sumo_physics.JunctionPhysics`
for the grid layouts, :class:`imanet_sumo.sumo_intersection.IntersectionPhysics`
for a user's network; each spec's ``make_physics`` builds one) offers ``reset(seeds, episode)``, ``enter(per_env, step)``, ``move(forward,
running, step) -> (progress, d, events, speed)``, ``finish(envs) -> {b:
conflicts}`` and ``close()``. Three ways, chosen by :func:`make_batch`:

- :class:`LocalBatch`: each env its own simulation in this process (B = 1 with
  libsumo, which runs one simulation per process; any B with TraCI);
- :class:`CopiesBatch`: one simulation of a network made of B copies of the
  level's network side by side (:func:`networks.cache.copies_network`), all in
  this process (the default for B > 1);
- :class:`WorkerBatch`: B worker processes, one SUMO each.

Only the physics is batched; slots, arrivals, rewards, metrics and observations
stay in the batch core (the grid code), so env b of a batch equals a single env
seeded ``s + b`` (SUMO draws no random numbers for these cars).

Which one is the default (``SumoJunctionConfig.batching``) was chosen by
measurement (``benchmarks.sumo_throughput``, 2-core machine shared with other
jobs, the trainer's batch sizes): sumo-junction-easy at B = 25, copies
10300-11200 env-steps/s against 4000-4100 for workers; sumo-junction-hard at
B = 7, 3300-3900 against 1900-2400; start-up 0.3 s against 10 s. The copies do
the same SUMO work with no inter-process traffic. Workers step their
simulations on separate cores, so they may win on a machine with many idle
cores, and they keep a segfaulting SUMO out of the training process.

Workers: each command goes to every worker first and the answers are collected
after, so the B simulations step concurrently. A worker that dies (a segfault in
SUMO, a kill) is noticed by its closed pipe or its exit code, never waited on
forever: the call raises :class:`~imanet_sumo.sumo_sim.SumoCrashError` and the
next reset starts a fresh worker.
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

from networks.cache import copy_prefix
from imanet_sumo.sumo_physics import BATCHINGS, end_ssm_run, prepare_sim
from imanet_sumo.sumo_sim import SumoCrashError, SumoError, SumoInstanceError, SumoStartError

# Exceptions a worker may send back, re-raised in the parent as the same type.
_ERRORS = {cls.__name__: cls for cls in (ValueError, FileNotFoundError, SumoError, SumoStartError,
                                         SumoInstanceError, SumoCrashError)}
_POLL_S = 1.0  # how often a waiting parent checks that the worker is still alive


def _empty_moves(spec, shape) -> tuple:
    """``move``'s result for B envs of which none moved."""
    return (spec.empty_state(shape[0]), np.zeros(shape, dtype=np.int64), [[] for _ in range(shape[0])],
            np.zeros(shape, dtype=np.float64))


def _put(out: tuple, b: int, res: tuple) -> None:
    """Write env b's ``JunctionPhysics.move`` result into a batch's ``move`` result."""
    out[0][b], out[1][b], out[2][b], out[3][b] = res


class LocalBatch:
    """B envs' physics in this process, each its own simulation (B = 1 with libsumo; any B with TraCI)."""

    def __init__(self, spec, num_envs: int):
        self.spec = spec
        self.envs = [spec.make_physics() for _ in range(num_envs)]

    def reset(self, seeds: list[int | None], episode: np.ndarray) -> None:
        for env, seed, ep in zip(self.envs, seeds, episode):
            env.reset(seed, int(ep))

    def enter(self, per_env: dict[int, tuple[list[int], list[int]]], step: np.ndarray) -> dict[int, list[dict]]:
        return {b: self.envs[b].enter(slots, routes, int(step[b])) for b, (slots, routes) in per_env.items()}

    def move(self, forward: np.ndarray, running: np.ndarray, step: np.ndarray):
        if len(self.envs) == 1:  # the common case, without the batch bookkeeping
            if not running[0]:
                return _empty_moves(self.spec, forward.shape)
            progress, d, events, speed = self.envs[0].move(forward[0], int(step[0]))
            return progress[None], d[None], [events], speed[None]
        out = _empty_moves(self.spec, forward.shape)
        for b in np.flatnonzero(running):
            _put(out, b, self.envs[b].move(forward[b], int(step[b])))
        return out

    def finish(self, envs: np.ndarray) -> dict[int, list[dict]]:
        return {b: self.envs[b].finish() for b in np.flatnonzero(envs).tolist()}

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker_main(conn: Connection) -> None:
    """Serve commands for one env's physics until told to close."""
    physics = conn.recv().make_physics()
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
    """One worker process (``python -m imanet_sumo.sumo_batching``) and its socket.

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
            [sys.executable, "-m", "imanet_sumo.sumo_batching", str(theirs.fileno())],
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
        spec: the :class:`~imanet_sumo.sumo_physics.PhysicsSpec` every worker runs.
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
        out = _empty_moves(self.spec, forward.shape)
        for b, res in enumerate(self._all("move", args)):
            if res is not None:
                _put(out, b, res)
        return out

    def finish(self, envs: np.ndarray) -> dict[int, list[dict]]:
        results = self._all("finish", [() if envs[b] else None for b in range(len(self.workers))])
        return {b: results[b] for b in np.flatnonzero(envs).tolist()}

    def close(self) -> None:
        self._finalizer()


class CopiesBatch:
    """B envs' SUMO physics in one simulation of B network copies (the interface of :class:`LocalBatch`).

    The SUMO seed of the batch is env 0's (``seed``); nothing here depends on it.

    Args:
        spec: the physics spec of one env (its ``copies`` builds the network).
        num_envs: B.
    """

    def __init__(self, spec, num_envs: int):
        net, rou, span = spec.copies(num_envs)
        self.spec = spec
        self.sim = spec.make_sim(str(net), str(rou))
        self.substeps = spec.substeps
        self.envs = [spec.make_physics(sim=self.sim, prefix=copy_prefix(b), x_offset=b * span)
                     for b in range(num_envs)]
        self._fresh = False

    def reset(self, seeds: list[int | None], episode: np.ndarray) -> None:
        prepare_sim(self.sim, seeds[0], self._fresh, [v for env in self.envs for v in env.vehicles()])
        self._fresh = False
        for env, ep in zip(self.envs, episode):
            env.begin(int(ep))

    def enter(self, per_env: dict[int, tuple[list[int], list[int]]], step: np.ndarray) -> dict[int, list[dict]]:
        return {b: self.envs[b].enter(slots, routes, int(step[b])) for b, (slots, routes) in per_env.items()}

    def move(self, forward: np.ndarray, running: np.ndarray, step: np.ndarray):
        out = _empty_moves(self.spec, forward.shape)
        for b, env in enumerate(self.envs):
            # A finished env's cars stop where they are while the others drive on.
            env.command(forward[b] if running[b] else np.zeros(forward.shape[1], dtype=bool))
        collisions, arrived = self.sim.advance(self.substeps)
        per_env: dict[int, list] = {}
        for c in collisions:  # each env reads only its own pairs (ids "c<b>_s<slot>.<n>")
            b = int(c.collider[1:c.collider.index("_")]) if c.collider.startswith("c") else -1
            per_env.setdefault(b, []).append(c)
        for b in np.flatnonzero(running):
            _put(out, b, self.envs[b].settle(per_env.get(int(b), []), arrived, int(step[b])))
        return out

    def finish(self, envs: np.ndarray) -> dict[int, list[dict]]:
        """The envs' conflicts; all envs of the one simulation end their episodes together."""
        if self.sim.ssm is None:
            return {b: [] for b in np.flatnonzero(envs).tolist()}
        if not envs.all():
            raise RuntimeError("network copies share one simulation: their episodes must end together")
        conflicts = end_ssm_run(self.sim)
        self._fresh = True
        return {b: env.conflict_records(conflicts) for b, env in enumerate(self.envs)}

    def close(self) -> None:
        self.sim.close()


def make_batch(spec, num_envs: int, batching: str, copies_allowed: bool = True):
    """The physics of ``num_envs`` envs of ``spec``, run the ``batching`` way where it applies.

    B = 1, or any B over TraCI (a SUMO server per env), is a :class:`LocalBatch`;
    libsumo B > 1 is a :class:`CopiesBatch` (``batching="copies"``, where the
    network can be copied) or a :class:`WorkerBatch`.
    """
    if num_envs > 1 and batching == "copies" and copies_allowed:
        return CopiesBatch(spec, num_envs)
    if worker_processes(num_envs, batching, spec.backend, copies_allowed):
        return WorkerBatch(spec, num_envs)
    return LocalBatch(spec, num_envs)


def worker_processes(num_envs: int, batching: str, backend: str, copies_allowed: bool = True) -> int:
    """How many SUMO worker processes :func:`make_batch` starts beside the run's own (B or 0).

    They step at once, so a run with them uses that many more cores; copies run in
    the run's process, and TraCI servers are stepped one after another.
    """
    copies = batching == "copies" and copies_allowed
    return num_envs if num_envs > 1 and backend == "libsumo" and not copies else 0


if __name__ == "__main__":
    _worker_main(Connection(int(sys.argv[1])))
