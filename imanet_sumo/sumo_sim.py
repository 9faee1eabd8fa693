"""One SUMO simulation, through libsumo or TraCI: every SUMO call of the project.

:class:`SumoSim` starts SUMO with the options the Traffic Junction needs, adds and
drives vehicles, steps the simulation and reads back collisions and distances.
The rest of the package never imports ``libsumo`` or ``traci``.

Why the care around starting:

- libsumo runs one simulation per process, and a second ``start`` silently
  resets the first. :class:`SumoSim` refuses a second live libsumo simulation in
  the process with :class:`SumoInstanceError` (TraCI simulations are separate
  processes, so any number may run).
- libsumo reports a failed start only as ``Process Error`` (SUMO's message goes
  to stderr), and a corrupt network file segfaults it, taking the Python process
  down. So before the first start with a given set of options, the files are
  checked (present, well-formed XML) and the same command is run once by the
  ``sumo`` binary in a subprocess with ``--end 0``; its error lines become the
  message of :class:`SumoStartError`.
- Any exception from SUMO while running marks the simulation crashed and raises
  :class:`SumoCrashError`; the next :meth:`SumoSim.start` (the env's next reset)
  starts a fresh one instead of talking to a dead one.

SUMO options set here (TASKS.md "SUMO version specifics"): ``--collision.action
warn`` (never ``none``, which turns detection off; never teleport or remove),
``--collision.check-junctions true``, ``--collision.mingap-factor 0`` (only
bodies that touch collide), ``--time-to-teleport -1``, ``--seed``, the step length.
"""

from __future__ import annotations

import itertools
import os
import shlex
import subprocess
import warnings
import weakref
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

BACKENDS = ("libsumo", "traci")

# Speed mode 32 keeps only bit 5 ("disregard right of way within intersections"):
# no safe speed, no acceleration/deceleration limits, no right of way, no red
# lights: a set speed applies at once. KINEMATIC_SPEED_MODE adds bits 1 and 2
# (regard the vehicle type's maximum acceleration and deceleration), so a set
# speed is approached within those limits and still nothing else is regarded.
# Lane-change mode 0: no lane changes of any kind.
SPEED_MODE = 32
KINEMATIC_SPEED_MODE = 32 | 2 | 4
LANE_CHANGE_MODE = 0

PREFLIGHT_TIMEOUT_S = 60
TRACI_RETRIES = 5


class SumoError(RuntimeError):
    """Base class of the SUMO errors of this module."""


class SumoStartError(SumoError):
    """SUMO could not start; the message holds the cause SUMO gave."""


class SumoInstanceError(SumoError):
    """A second libsumo simulation was asked for in a process that runs one."""


class SumoCrashError(SumoError):
    """The simulation failed while running; the next start makes a fresh one."""


@dataclass(frozen=True)
class Collision:
    """One collision as SUMO reports it in ``simulation.getCollisions()``.

    Attributes:
        collider: id of the vehicle SUMO blames (the follower on a lane).
        victim: id of the other vehicle.
        kind: SUMO's collision type (``collision``, ``frontal``, ``junction``, ...).
        lane: the lane id where it happened (internal lanes start with ``:``).
        pos: position along ``lane`` in metres.
        collider_speed, victim_speed: speeds in m/s at the time.
        time: SUMO time in seconds.
        x, y: network coordinates of the collider's front bumper at that time.
    """

    collider: str
    victim: str
    kind: str
    lane: str
    pos: float
    collider_speed: float
    victim_speed: float
    time: float
    x: float
    y: float


def sumo_home() -> str:
    """``SUMO_HOME`` of the installed ``eclipse-sumo`` wheel.

    Raises:
        SumoStartError: the wheel is not installed.
    """
    try:
        import sumo
    except ImportError as err:
        raise SumoStartError("the eclipse-sumo wheel is not installed (pip install 'imanet-sumo[sumo]')") from err
    return sumo.SUMO_HOME


def sumo_binary(gui: bool = False) -> str:
    """Path of ``sumo`` (or ``sumo-gui``) from the ``eclipse-sumo`` wheel."""
    binary = os.path.join(sumo_home(), "bin", "sumo-gui" if gui else "sumo")
    if not os.path.exists(binary):
        raise SumoStartError(f"{os.path.basename(binary)} not found at {binary}")
    return binary


def _check_xml(path: Path, what: str) -> None:
    """Raise a clear error if ``path`` is missing, unreadable or not well-formed XML."""
    if not path.is_file():
        raise FileNotFoundError(f"SUMO {what} file {path} does not exist")
    try:
        for _ in ET.iterparse(path, events=("end",)):
            pass
    except ET.ParseError as err:
        raise SumoStartError(f"SUMO {what} file {path} is corrupt: not well-formed XML ({err})") from None
    except OSError as err:
        raise SumoStartError(f"SUMO {what} file {path} cannot be read: {err}") from None


_PREFLIGHT_OK: set[tuple[str, ...]] = set()


def _preflight(args: Sequence[str]) -> None:
    """Run ``sumo ARGS --end 0`` once per argument list; raise SUMO's error if it fails."""
    key = tuple(args)
    if key in _PREFLIGHT_OK:
        return
    cmd = [sumo_binary(), *args, "--end", "0"]
    env = {**os.environ, "SUMO_HOME": sumo_home()}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=PREFLIGHT_TIMEOUT_S, env=env)
    except subprocess.TimeoutExpired:
        raise SumoStartError(f"SUMO did not load within {PREFLIGHT_TIMEOUT_S} s: {shlex.join(cmd)}") from None
    if proc.returncode != 0:
        lines = [ln.strip() for ln in (proc.stderr + proc.stdout).splitlines()]
        errors = [ln for ln in lines if ln and not ln.startswith(("Warning", "Quitting"))]
        if proc.returncode < 0:
            cause = f"SUMO crashed with signal {-proc.returncode} while loading (a corrupt input file?)"
        else:
            cause = "; ".join(errors) or f"exit status {proc.returncode}"
        raise SumoStartError(f"SUMO failed to start: {cause} [command: {shlex.join(cmd)}]")
    _PREFLIGHT_OK.add(key)


# The one libsumo simulation of this process, if any (weak: a SumoSim that was
# garbage-collected without close() no longer blocks a new one).
_LIBSUMO_OWNER: weakref.ref | None = None
_TRACI_LABELS = itertools.count()


def _libsumo_module():
    try:
        import libsumo
    except ImportError as err:
        raise SumoStartError("the libsumo wheel is not installed (pip install 'imanet-sumo[sumo]')") from err
    return libsumo


class SumoSim:
    """A SUMO simulation of one network, started on demand and restartable.

    Args:
        net_file: the ``.net.xml`` file.
        route_file: the routes file (vehicle types and the named routes).
        step_length: SUMO's step length in seconds.
        backend: ``"libsumo"`` (in-process, fast) or ``"traci"`` (a ``sumo``
            subprocess over a socket; needed for ``sumo-gui``).
        gui: run ``sumo-gui`` (TraCI backend only).
        extra_options: more SUMO command-line options, appended as given.
        ssm: put SUMO's SSM device on every vehicle with these settings
            (:mod:`imanet_sumo.ssm`); each (re)load writes a new output file and
            :attr:`finished_ssm_file` names the complete one of the simulation
            the (re)load ended.
    """

    def __init__(
        self,
        net_file: str | os.PathLike,
        route_file: str | os.PathLike,
        *,
        step_length: float = 0.25,
        backend: str = "libsumo",
        gui: bool = False,
        extra_options: Sequence[str] = (),
        ssm=None,
    ):
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r}: must be one of {', '.join(BACKENDS)}")
        if gui and backend != "traci":
            raise ValueError("gui=True: sumo-gui needs backend='traci'")
        self.net_file = Path(net_file)
        self.route_file = Path(route_file)
        self.step_length = float(step_length)
        self.backend = backend
        self.gui = gui
        self.extra_options = tuple(extra_options)
        self.seed: int | None = None
        self.crashed = False
        self._api: Any = None  # the libsumo module or a traci Connection while live
        self._label: str | None = None
        self.ssm = ssm
        self._ssm_dir: str | None = None
        self._loads = 0  # (re)loads so far: which of the two SSM files is being written
        self.finished_ssm_file: Path | None = None
        self._types: dict[str, tuple[str, float, float]] = {}  # vehicle types to create on each load
        self.signals_off: tuple[str, ...] = ()  # traffic lights switched off on each load

    # ------------------------------------------------------------- lifecycle

    @property
    def live(self) -> bool:
        """True while a simulation is running (started, not closed, not crashed)."""
        return self._api is not None and not self.crashed

    def ssm_file(self, index: int | None = None) -> Path:
        """SSM output file ``index`` (0 or 1) of this simulation; None: the preflight's
        (one path for every simulation, so the preflight of one set of options runs once)."""
        import tempfile

        if index is None:
            return Path(tempfile.gettempdir()) / f"imanet-sumo-ssm-preflight-{os.getuid()}.xml"
        if self._ssm_dir is None:
            self._ssm_dir = tempfile.mkdtemp(prefix="imanet-sumo-ssm-")
        return Path(self._ssm_dir) / f"ssm-{index}.xml"

    def options(self, seed: int, ssm_index: int | None = None) -> list[str]:
        """The SUMO command-line options (without the binary) for ``seed``
        (and with the SSM device, output file ``ssm_index``)."""
        opts = [
            "--net-file", str(self.net_file),
            "--route-files", str(self.route_file),
            "--step-length", repr(self.step_length),
            "--seed", str(int(seed)),
            "--collision.action", "warn",
            "--collision.check-junctions", "true",
            "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1",
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
            "--xml-validation", "never",
        ]
        if self.gui:
            opts += ["--start", "true", "--quit-on-end", "true"]
        if self.ssm is not None:
            opts += self.ssm.options(self.ssm_file(ssm_index))
        return opts + list(self.extra_options)

    def start(self, seed: int) -> None:
        """Start the simulation with ``--seed seed``, or reload a live one.

        A crashed simulation is closed and started afresh.

        Raises:
            FileNotFoundError: the network or routes file is missing.
            SumoStartError: SUMO refused the files or options (its message included).
            SumoInstanceError: another libsumo simulation is live in this process.
        """
        seed = int(seed)
        if self.crashed:
            self.close()  # before the options: closing removes the SSM folder they name
        opts = self.options(seed, self._loads % 2)
        if self._api is None:
            _check_xml(self.net_file, "network")
            _check_xml(self.route_file, "routes")
            # The seed does not change what loads, so one preflight serves every seed.
            _preflight(self.options(0))
            if self.backend == "libsumo":
                self._start_libsumo(opts)
            else:
                self._start_traci(opts)
            self.finished_ssm_file = None
        else:
            # Both libsumo (the module) and a TraCI Connection offer load(args).
            self._call("reload", lambda api: api.load(opts))
            # The reload ended the previous simulation, which closed its SSM file.
            self.finished_ssm_file = self.ssm_file((self._loads - 1) % 2) if self.ssm is not None else None
        self._loads += 1
        self.seed = seed
        self._serial = 0
        for type_id, (base, accel, decel) in self._types.items():
            self._create_type(type_id, base, accel, decel)
        if self.signals_off:
            def switch_off(api):
                for tls in self.signals_off:
                    api.trafficlight.setProgram(tls, "off")
            self._call("trafficlight.setProgram", switch_off)

    def define_type(self, type_id: str, base: str, accel: float, decel: float) -> None:
        """A vehicle type ``type_id``: ``base`` with these acceleration and deceleration
        limits (m/s^2); made now if the simulation runs, and again after every (re)load."""
        self._types[type_id] = (base, float(accel), float(decel))
        if self.live:
            self._create_type(type_id, base, float(accel), float(decel))

    def _create_type(self, type_id: str, base: str, accel: float, decel: float) -> None:
        def run(api):
            vt = api.vehicletype
            vt.copy(base, type_id)
            vt.setAccel(type_id, accel)
            vt.setDecel(type_id, decel)
            vt.setEmergencyDecel(type_id, decel)
        self._call("vehicletype", run)

    def _start_libsumo(self, opts: list[str]) -> None:
        global _LIBSUMO_OWNER
        libsumo = _libsumo_module()
        owner = _LIBSUMO_OWNER() if _LIBSUMO_OWNER is not None else None
        if owner is not None and owner is not self and owner._api is not None:
            raise SumoInstanceError(
                "a libsumo simulation is already live in this process (network "
                f"{owner.net_file.name}); libsumo runs one simulation per process and a second "
                "start would silently reset the first. Close the other env first, or run this one "
                "outside this process: backend='traci' (a SUMO server of its own), or "
                "make_batch_env(..., num_envs=B, batching='workers') with B >= 2 (one SUMO per worker process)."
            )
        if owner is None and _LIBSUMO_OWNER is not None:
            # Its owner was garbage-collected without close(): end that simulation.
            try:
                libsumo.close()
            except Exception:  # noqa: BLE001 - nothing was running after all
                pass
        try:
            libsumo.start([sumo_binary(), *opts])
        except Exception as err:  # noqa: BLE001 - libsumo raises its own TraCIException
            raise SumoStartError(f"libsumo failed to start SUMO: {err}") from err
        self._api = libsumo
        # The raw step: libsumo.simulationStep also runs TraCI step listeners, which we never add.
        self._step = getattr(libsumo, "_libsumo_step", libsumo.simulationStep)
        _LIBSUMO_OWNER = weakref.ref(self)

    def _start_traci(self, opts: list[str]) -> None:
        try:
            import traci
        except ImportError as err:
            raise SumoStartError("the traci package is not installed (pip install 'imanet-sumo[sumo]')") from err
        if self.gui and os.name == "posix" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise SumoStartError("sumo-gui needs a screen: neither DISPLAY nor WAYLAND_DISPLAY is set")
        self._label = f"imanet-sumo-{os.getpid()}-{next(_TRACI_LABELS)}"
        try:
            # Few retries: a server that dies at once (no display, bad input) is not
            # worth a minute of new attempts; our networks load in well under a second.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # traci warns on each retry; the error says it all
                traci.start([sumo_binary(self.gui), *opts], label=self._label, doSwitch=False,
                            stdout=subprocess.DEVNULL, numRetries=TRACI_RETRIES)
        except Exception as err:  # noqa: BLE001 - traci raises FatalTraCIError / TraCIException
            raise SumoStartError(f"TraCI failed to start SUMO: {err}") from err
        self._api = traci.getConnection(self._label)
        self._step = self._api.simulationStep

    @property
    def pid(self) -> int | None:
        """Process id of the SUMO server (TraCI backend), else None."""
        process = getattr(self._api, "_process", None)
        return None if process is None else process.pid

    def close(self) -> None:
        """End the simulation (safe to call twice, or on a crashed one)."""
        global _LIBSUMO_OWNER
        api, self._api = self._api, None
        self.crashed = False
        if api is not None:
            try:
                api.close()
            except Exception:  # noqa: BLE001 - a dead simulation cannot be closed cleanly
                pass
        if self._ssm_dir is not None:
            import shutil

            shutil.rmtree(self._ssm_dir, ignore_errors=True)
            self._ssm_dir = None
            self.finished_ssm_file = None
        if api is None:
            return
        if self.backend == "libsumo" and _LIBSUMO_OWNER is not None and _LIBSUMO_OWNER() is self:
            _LIBSUMO_OWNER = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def _call(self, what: str, fn):
        """Run ``fn(api)``; any SUMO failure marks the simulation crashed."""
        if self._api is None or self.crashed:
            raise SumoCrashError(f"SUMO is not running ({what}); reset the env to restart it")
        try:
            return fn(self._api)
        except Exception as err:  # noqa: BLE001 - libsumo/traci raise several types
            self.crashed = True
            raise SumoCrashError(
                f"SUMO failed during {what}: {type(err).__name__}: {err}; "
                "the simulation is restarted on the next reset"
            ) from err

    def _raise_if_fatal(self, err: Exception, what: str) -> None:
        """A lost connection is a crash, not a refusal of one vehicle."""
        if type(err).__name__ == "FatalTraCIError":
            self.crashed = True
            raise SumoCrashError(f"SUMO failed during {what}: {err}; the simulation is restarted on the next reset") \
                from err

    # -------------------------------------------------------------- vehicles

    def vehicle_ids(self) -> tuple[str, ...]:
        """Ids of the vehicles on the road now."""
        return self._call("getIDList", lambda api: tuple(api.vehicle.getIDList()))

    def time(self) -> float:
        """The current SUMO time in seconds."""
        return self._call("getTime", lambda api: api.simulation.getTime())

    def new_vehicle_id(self, tag: str) -> str:
        """A vehicle id not used before in this simulation run."""
        self._serial += 1
        return f"{tag}.{self._serial}"

    def insert(self, veh_id: str, route_id: str, lane_id: str, lane_pos: float, type_id: str = "car",
               color: tuple[int, int, int] | None = None, speed: float = 0.0,
               speed_mode: int = SPEED_MODE) -> str | None:
        """Put a vehicle on the road now: ``lane_pos`` metres along ``lane_id``.

        The vehicle is added with ``depart="now"`` and then placed by ``moveTo``,
        which inserts it at once (SUMO's ordinary insertion would wait for a safe
        gap, while a Traffic Junction car enters when drawn). Speed mode and
        lane-change mode are set so it ignores SUMO's safety rules (``speed_mode``:
        :data:`SPEED_MODE` or :data:`KINEMATIC_SPEED_MODE`); it starts at
        ``speed`` (m/s) and is held there until told otherwise. ``color`` (RGB)
        paints it, for the GUI.

        Returns:
            None on success, else SUMO's reason for refusing the vehicle (the
            simulation stays usable).
        """
        api = self._api
        if api is None or self.crashed:
            raise SumoCrashError("SUMO is not running (insert); reset the env to restart it")
        try:
            api.vehicle.add(veh_id, route_id, typeID=type_id, depart="now", departSpeed="0")
        except Exception as err:  # noqa: BLE001 - an invalid route / type / id
            self._raise_if_fatal(err, "vehicle.add")
            return f"{type(err).__name__}: {err}"
        try:
            api.vehicle.moveTo(veh_id, lane_id, float(lane_pos))
            api.vehicle.setSpeedMode(veh_id, speed_mode)
            api.vehicle.setLaneChangeMode(veh_id, LANE_CHANGE_MODE)
            if speed:
                api.vehicle.setPreviousSpeed(veh_id, float(speed))  # its speed now, not only a target
            api.vehicle.setSpeed(veh_id, float(speed))
            if color is not None:
                api.vehicle.setColor(veh_id, (*color, 255))
        except Exception as err:  # noqa: BLE001 - refused placement
            self._raise_if_fatal(err, "vehicle.moveTo")
            try:
                api.vehicle.remove(veh_id)
            except Exception:  # noqa: BLE001 - it never got onto the road
                pass
            return f"{type(err).__name__}: {err}"
        return None

    def remove(self, veh_ids: Sequence[str]) -> None:
        """Take vehicles off the road (those already gone are skipped)."""
        def run(api):
            present = set(api.vehicle.getIDList())
            for v in veh_ids:
                if v in present:
                    api.vehicle.remove(v)
        self._call("remove", run)

    def set_speeds(self, veh_ids: Sequence[str], speeds: Sequence[float]) -> None:
        """Hold each vehicle at its speed (m/s) until told otherwise."""
        def run(api):
            set_speed = api.vehicle.setSpeed
            for v, s in zip(veh_ids, speeds):
                set_speed(v, s)
        self._call("setSpeed", run)

    def advance(self, substeps: int) -> tuple[list[Collision], set[str]]:
        """Run ``substeps`` SUMO steps (one decision step).

        Returns:
            ``(collisions, arrived)``: one :class:`Collision` per pair of vehicles
            that SUMO reported colliding on any of the steps (its first report,
            with the collider's front position at that time), and the ids of
            vehicles that reached the end of their route.
        """
        def run(api):
            collisions: dict[frozenset, Collision] = {}
            arrived: set[str] = set()
            sim = api.simulation
            step, get_collisions, get_arrived = self._step, sim.getCollisions, sim.getArrivedIDList
            for _ in range(substeps):
                step()
                for c in get_collisions():
                    pair = frozenset((c.collider, c.victim))
                    if pair in collisions:
                        continue
                    try:
                        x, y = api.vehicle.getPosition(c.collider)
                    except Exception:  # noqa: BLE001 - the collider arrived on this very step
                        x, y = float("nan"), float("nan")
                    collisions[pair] = Collision(c.collider, c.victim, c.type, c.lane, c.pos, c.colliderSpeed,
                                                 c.victimSpeed, sim.getTime(), x, y)
                arrived.update(get_arrived())
            return list(collisions.values()), arrived
        return self._call("simulationStep", run)

    def car_states(self, veh_ids: Sequence[str]) -> list[tuple]:
        """``((x, y), angle, speed, lane id, lane position, odometer)`` of each vehicle now.

        Per-car getters, not a subscription: SUMO refreshes subscriptions after
        every SUMO step, and a decision step is several of them, so a subscription
        measured 12 % slower at B = 1 and 34 % slower for 16 network copies
        (``sumo-intersection``, 4 SUMO steps per decision).
        """
        def run(api):
            v = api.vehicle
            return [(v.getPosition(i), v.getAngle(i), v.getSpeed(i), v.getLaneID(i), v.getLanePosition(i),
                     v.getDistance(i)) for i in veh_ids]
        return self._call("getPosition", run)

    def speeds(self, veh_ids: Sequence[str]) -> list[float]:
        """Current speeds (m/s)."""
        return self._call("getSpeed", lambda api: [api.vehicle.getSpeed(v) for v in veh_ids])

    def set_previous_speeds(self, veh_ids: Sequence[str], speeds: Sequence[float]) -> None:
        """Set each vehicle's current speed (m/s) as if it had driven at it (no acceleration limit)."""
        def run(api):
            for v, s in zip(veh_ids, speeds):
                api.vehicle.setPreviousSpeed(v, s)
        self._call("setPreviousSpeed", run)

    def distances(self, veh_ids: Sequence[str]) -> list[float]:
        """Odometer readings (m driven since insertion, as SUMO counts them)."""
        return self._call("getDistance", lambda api: [api.vehicle.getDistance(v) for v in veh_ids])

    def position(self, veh_id: str) -> tuple[float, float]:
        """Network ``(x, y)`` of a vehicle's front bumper."""
        return self._call("getPosition", lambda api: tuple(api.vehicle.getPosition(veh_id)))

    def lane_positions(self, veh_ids: Sequence[str]) -> list[tuple[str, float]]:
        """``(lane id, position along the lane)`` of each vehicle."""
        def run(api):
            v = api.vehicle
            return [(v.getLaneID(i), v.getLanePosition(i)) for i in veh_ids]
        return self._call("getLaneID", run)

    def lane_order(self, lane_id: str) -> tuple[str, ...]:
        """The vehicles on a lane in SUMO's own order (upstream first)."""
        return self._call("getLastStepVehicleIDs", lambda api: tuple(api.lane.getLastStepVehicleIDs(lane_id)))

    def reseat_out(self, veh_id: str, via_lane: str) -> None:
        """First half of re-seating a vehicle: move it to ``via_lane`` (of its route).

        SUMO keeps each lane's vehicles in an order it never re-sorts; a car that
        passes through another (possible here, as cars ignore safety) leaves that
        order wrong, and SUMO then reports the pair as colliding on every step
        until one of them leaves the lane. Taking the lane's vehicles off it and
        putting them back upstream-first (:meth:`reseat_in`), with no SUMO step in
        between, re-inserts them in sorted places without moving them. SUMO's
        odometer jumps on the way, so callers re-read :meth:`distances`.
        """
        self._call("moveTo", lambda api: api.vehicle.moveTo(veh_id, via_lane, 0.0))

    def reseat_in(self, veh_id: str, lane_id: str, lane_pos: float) -> None:
        """Second half of re-seating: put the vehicle back at ``lane_pos`` on ``lane_id``."""
        self._call("moveTo", lambda api: api.vehicle.moveTo(veh_id, lane_id, float(lane_pos)))


def parse_options(text: str) -> tuple[str, ...]:
    """Split a string of extra SUMO options the way a shell would."""
    try:
        return tuple(shlex.split(text))
    except ValueError as err:
        raise ValueError(f"sumo_options={text!r}: not a valid option string ({err})") from None
