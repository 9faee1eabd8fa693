"""Batched SUMO Traffic Junctions: B envs' physics, two ways.

libsumo runs one simulation per process, so a batch of B envs needs either

- :class:`CopiesBatch`: one simulation of a network made of B copies of the
  level's network side by side (ids prefixed ``c<b>_``, 50 m apart, so cars of
  different envs never meet), all in this process; or
- :class:`WorkerBatch`: B worker processes, one SUMO each.

Either way only the physics is batched here; slots, arrivals, rewards, metrics
and observations stay in the batch core (the grid code), so env b of a batch
equals a single env seeded ``s + b`` (SUMO draws no random numbers for these
cars: every speed is set by the env).

Which one is the default (``SumoJunctionConfig.batching``) was chosen by
measurement (``benchmarks.sumo_throughput.batched``, 2-core machine shared with
other jobs, the trainer's batch sizes): sumo-junction-easy at B = 25, copies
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

from imanet_sumo.sumo_sim import SumoCrashError, SumoError, SumoInstanceError, SumoSim, SumoStartError, parse_options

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


# ------------------------------------------------------------ network copies

COPY_GAP_M = 50.0  # free space between two copies of the network


def copy_prefix(b: int) -> str:
    """Id prefix of env b's copy of the network."""
    return f"c{b}_"


def copies_network(spec, num_envs: int) -> tuple[Path, Path, float]:
    """The network and routes files of ``num_envs`` copies of ``spec``'s level (cached).

    Built from the same plan as the shipped network (:func:`networks.generate.plan`)
    with every node, edge and route id prefixed and each copy shifted east; the
    lane lengths of every copy are checked against the original's tracks.

    Returns:
        ``(net_file, route_file, span)``: span = metres between two copies' origins.
    """
    import shutil
    import tempfile
    import xml.etree.ElementTree as ET

    import networks
    from networks.generate import Plan, plan, run_netconvert, write_plain

    tracks = networks.load_tracks(spec.cells_file)
    cell_length = float(ET.parse(spec.cells_file).getroot().get("cellLength"))
    base = plan(spec.level, cell_length)
    span = max(x for _, x, _, _ in base.nodes) + COPY_GAP_M
    import hashlib

    from imanet_sumo.sumo_junction import generator_version

    # The copies follow the generator's code and the original's files: a change of either rebuilds them.
    source_hash = hashlib.sha1(Path(spec.net_file).read_bytes() + Path(spec.route_file).read_bytes()).hexdigest()[:8]
    root = Path(tempfile.gettempdir()) / f"imanet-sumo-networks-{os.getuid()}" / "copies"
    target = root / f"{spec.level}-L{cell_length:g}-B{num_envs}-{generator_version()}{source_hash}"
    net, rou = target / "copies.net.xml", target / "copies.rou.xml"
    if net.is_file() and rou.is_file():
        return net, rou, span
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
    try:
        prefixes = [copy_prefix(b) for b in range(num_envs)]
        combined = Plan(
            level=spec.level, cell_length=base.cell_length,
            nodes=tuple((p + i, x + k * span, y, t) for k, p in enumerate(prefixes) for i, x, y, t in base.nodes),
            edges=tuple((p + e, p + a, p + z) for p in prefixes for e, a, z in base.edges),
            connections=tuple((p + a, p + z) for p in prefixes for a, z in base.connections),
            route_edges=(),
        )
        run_netconvert(write_plain(combined, tmp), tmp / net.name)
        lengths = {el.get("id"): float(el.get("length")) for el in ET.parse(tmp / net.name).getroot().iter("lane")}
        for p in prefixes:
            for t in tracks:
                for lane, length in zip(t.lanes, t.lane_length):
                    got = lengths.get(":" + p + lane[1:] if lane.startswith(":") else p + lane)
                    if got is None or abs(got - length) > 0.011:
                        raise RuntimeError(f"network copy {p}: lane {lane} is {got} m, the original {length} m")
        source = ET.parse(spec.route_file).getroot()
        routes = ET.Element("routes")
        routes.extend(source.iter("vType"))
        for p in prefixes:
            for r in source.iter("route"):
                ET.SubElement(routes, "route", {"id": p + r.get("id"),
                                                "edges": " ".join(p + e for e in r.get("edges").split())})
        ET.ElementTree(routes).write(tmp / rou.name, encoding="UTF-8", xml_declaration=True)
        try:
            os.replace(tmp, target)  # atomic: a reader sees all files or none
        except OSError:
            if not net.is_file():  # not a concurrent build of the same files
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return net, rou, span


class CopiesBatch:
    """B envs' SUMO physics in one simulation of B network copies (interface of ``LocalBatch``).

    The SUMO seed of the batch is env 0's (``seed``); nothing here depends on it.

    Args:
        spec: the :class:`~imanet_sumo.sumo_junction.PhysicsSpec` of one env.
        num_envs: B.
    """

    def __init__(self, spec, num_envs: int):
        from imanet_sumo.sumo_junction import JunctionPhysics

        net, rou, span = copies_network(spec, num_envs)
        self.sim = SumoSim(net, rou, step_length=spec.step_length, backend=spec.backend, gui=spec.gui,
                           extra_options=parse_options(spec.sumo_options))
        self.substeps = spec.substeps
        self.envs = [JunctionPhysics(spec, sim=self.sim, prefix=copy_prefix(b), x_offset=b * span)
                     for b in range(num_envs)]

    def reset(self, seeds: list[int | None], episode: np.ndarray) -> None:
        from imanet_sumo.sumo_junction import start_sim

        if seeds[0] is not None or not self.sim.live:
            start_sim(self.sim, seeds[0])
        else:
            self.sim.remove([v for env in self.envs for v in env.vehicles()])
        for env, ep in zip(self.envs, episode):
            env.begin(int(ep))

    def enter(self, per_env: dict[int, tuple[list[int], list[int]]], step: np.ndarray) -> dict[int, list[dict]]:
        return {b: self.envs[b].enter(slots, routes, int(step[b])) for b, (slots, routes) in per_env.items()}

    def move(self, forward: np.ndarray, running: np.ndarray, step: np.ndarray):
        progress = np.zeros(forward.shape, dtype=np.int64)
        d = np.zeros(forward.shape, dtype=np.int64)
        events: list[list[dict]] = [[] for _ in self.envs]
        for b, env in enumerate(self.envs):
            # A finished env's cars stop where they are while the others drive on.
            env.command(forward[b] if running[b] else np.zeros(forward.shape[1], dtype=bool))
        collisions, arrived = self.sim.advance(self.substeps)
        for b in np.flatnonzero(running):
            progress[b], d[b], events[b] = self.envs[b].settle(collisions, arrived, int(step[b]))
        return progress, d, events

    def close(self) -> None:
        self.sim.close()


if __name__ == "__main__":
    _worker_main(Connection(int(sys.argv[1])))
