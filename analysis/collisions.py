"""Collision statistics of SUMO evaluations: the event table, its aggregates, a map.

The SUMO env writes ``eval/<env_id>/collisions.csv``, one row per collision event
(a pair of cars that ``simulation.getCollisions()`` reported during one decision
step, counted once per pair and step). The columns this module reads
(:data:`EVENT_COLUMNS`; only ``episode`` and ``step`` are required, the others are
NA where the file lacks them, and extra columns are kept):

==============  ==========================================================
episode         evaluation episode (as in episodes.csv)
step            decision step of the episode (0-based)
sumo_time       SUMO seconds since the episode started, at the report
junction        SUMO junction id; empty on a plain lane (derived from an
                internal lane id ``:<junction>_<link>_<lane>`` when absent)
lane            SUMO lane id where it happened
x, y            network coordinates of the collision, metres
collider        SUMO vehicle id of the colliding car
victim          SUMO vehicle id of the other car
collider_route  route name (gridworld.junction_layout route table)
victim_route    route name of the victim
collider_speed  m/s at the collision
victim_speed    m/s at the collision
sumo_type       SUMO's collision type (``collision``, ``frontal``, ``junction``...)
==============  ==========================================================

The names of the SUMO env's event dicts (``car_a/car_b``, ``route_a/route_b``,
``speed_a/speed_b``, ``type``) and of ``imanet_sumo.sumo_sim.Collision``
(``kind``, ``time``) are accepted too and renamed (:data:`ALIASES`).

Added here: ``location`` (the junction id, or ``lane <id>`` off junctions),
``location_kind`` (``junction`` / ``lane``) and ``route_pair`` (the two routes,
sorted, joined by `` + ``).

Near misses: SUMO evaluations with the SSM device also write
``eval/<env_id>/conflicts.csv``, one row per SSM conflict (columns of
:meth:`imanet_sumo.sumo_physics.JunctionPhysics.conflict_records`: ``episode,
step, end_step, begin, end, car_a, car_b, route_a, route_b, junction, kind,
min_ttc, pet, max_drac, x, y``). :func:`read_conflicts` / :func:`load_conflicts`
read them with the same ``location``, ``location_kind`` (``junction`` /
``road``) and ``route_pair`` columns, and :func:`conflict_stats` gives the same
aggregates as for collisions (per episode, junction, route pair and step).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._io import new_figure, save_figure, write_table
from analysis.runs import (EVAL_DIRS, NETWORK_FAMILY, SUMO_FAMILIES, BrokenRunWarning, _prepend, _run_columns,
                           eval_dir_name, evaluated_net_file, evaluation_folders, read_runs, runs_at, split_env_id)

COLLISIONS_FILE = "collisions.csv"
CONFLICTS_FILE = "conflicts.csv"
CONFLICT_COLUMNS = ("episode", "step", "end_step", "begin", "end", "car_a", "car_b", "route_a", "route_b",
                    "junction", "kind", "min_ttc", "pet", "max_drac", "x", "y")
_CONFLICT_NUMERIC = ("episode", "step", "end_step", "begin", "end", "car_a", "car_b", "min_ttc", "pet",
                     "max_drac", "x", "y")
EVENT_COLUMNS = (
    "episode", "step", "sumo_time", "junction", "lane", "x", "y", "collider", "victim",
    "collider_route", "victim_route", "collider_speed", "victim_speed", "sumo_type",
)
REQUIRED_EVENTS = ("episode", "step")
#: other names of event columns, renamed to ours when ours is absent.
ALIASES = {
    # imanet_sumo.sumo_junction event dicts (car_a is the collider's slot)
    "car_a": "collider", "car_b": "victim", "route_a": "collider_route", "route_b": "victim_route",
    "speed_a": "collider_speed", "speed_b": "victim_speed", "type": "sumo_type",
    # imanet_sumo.sumo_sim.Collision fields
    "kind": "sumo_type", "time": "sumo_time",
}
_NUMERIC = ("episode", "step", "sumo_time", "x", "y", "collider_speed", "victim_speed")


def _with_columns(frame: pd.DataFrame, what: str, columns, numeric) -> pd.DataFrame:
    """A copy of ``frame`` with every one of ``columns`` (NA where absent) and ``numeric`` ones as numbers.

    Raises:
        ValueError: ``episode`` or ``step`` is missing.
    """
    missing = [c for c in REQUIRED_EVENTS if c not in frame.columns]
    if missing:
        raise ValueError(f"{what} lack column(s) {', '.join(missing)}; required: {', '.join(REQUIRED_EVENTS)}")
    out = frame.copy()
    for col in columns:
        if col not in out.columns:
            out[col] = np.nan if col in numeric else None
    for col in numeric:
        out[col] = pd.to_numeric(out[col], errors="coerce")
    return out


def junction_of_lane(lane) -> str | None:
    """The junction id of a SUMO internal lane id (``":J0_3_0"`` -> ``"J0"``), else None."""
    if not isinstance(lane, str) or not lane.startswith(":"):
        return None
    parts = lane[1:].rsplit("_", 2)
    return parts[0] if len(parts) == 3 else None


def normalise_events(events: pd.DataFrame) -> pd.DataFrame:
    """Give an event table every column of :data:`EVENT_COLUMNS` plus the derived ones.

    Raises:
        ValueError: ``episode`` or ``step`` is missing.
    """
    renames: dict[str, str] = {}
    for alias, name in ALIASES.items():  # of two aliases of one column, the first wins
        if alias in events.columns and name not in events.columns and name not in renames.values():
            renames[alias] = name
    out = _with_columns(events.rename(columns=renames), "collision events", EVENT_COLUMNS, _NUMERIC)
    junction = out["junction"].astype(object).where(out["junction"].notna() & (out["junction"].astype(str) != ""), None)
    derived = out["lane"].map(junction_of_lane)
    out["junction"] = junction.where(junction.notna(), derived)
    on_junction = out["junction"].notna()
    out["location_kind"] = np.where(on_junction, "junction", "lane")
    out["location"] = np.where(on_junction, out["junction"].astype(str), "lane " + out["lane"].astype(str))
    out["route_pair"] = _route_pair(out["collider_route"], out["victim_route"])
    return out


def _load_tables(paths, file_name: str, reader, empty, checkpoint: str = "best") -> pd.DataFrame:
    """Every ``eval/*/<file_name>`` (``eval-last/`` for the last checkpoint) of the runs at
    ``paths``, read by ``reader``, with the run columns."""
    eval_dir_name(checkpoint)  # a bad name fails before anything is read
    frames = []
    for info in runs_at(paths):
        for path in (folder / file_name for folder in evaluation_folders(info.path, checkpoint, file_name)):
            eval_env = path.parent.name
            try:
                events = reader(path)
            except ValueError as err:
                warnings.warn(f"skipping {str(path)!r}: {err}", BrokenRunWarning, stacklevel=2)
                continue
            cols = _run_columns(info)
            cols.update(train_env=info.env_id, eval_env=eval_env, eval_level=split_env_id(eval_env)[1])
            if split_env_id(eval_env)[0] == NETWORK_FAMILY:  # the network played (a transfer's is not the run's)
                cols["eval_net_file"] = evaluated_net_file(path.parent) or str(info.overrides.get("net_file", ""))
            frames.append(_prepend(events, cols))
    if not frames:
        return empty().assign(run=None, eval_env=None)
    return pd.concat(frames, ignore_index=True).sort_values(["run", "eval_env", "episode", "step"], kind="stable", ignore_index=True)


def load_collisions(paths, checkpoint: str = "best") -> pd.DataFrame:
    """Every collision event in ``eval/*/collisions.csv`` of the runs at ``paths``
    (``eval-last/*/`` with ``checkpoint="last"``; ``paths`` as :func:`analysis.runs.load_runs` takes them).

    Returns:
        The run columns of :func:`analysis.runs.load_runs`, ``train_env``,
        ``eval_env`` and the normalised events (:func:`normalise_events`). A
        collisions.csv with a header and no rows is an evaluation without
        collisions; an empty, truncated or corrupt one is skipped with a
        :class:`~analysis.runs.BrokenRunWarning`.
    """
    return _load_tables(paths, COLLISIONS_FILE, read_events,
                        lambda: normalise_events(pd.DataFrame(columns=list(REQUIRED_EVENTS))), checkpoint)


def load_conflicts(paths, checkpoint: str = "best") -> pd.DataFrame:
    """Every SSM conflict in ``eval/*/conflicts.csv`` of the runs at ``paths`` (as :func:`load_collisions`)."""
    return _load_tables(paths, CONFLICTS_FILE, read_conflicts,
                        lambda: normalise_conflicts(pd.DataFrame(columns=list(REQUIRED_EVENTS))), checkpoint)


#: Columns of the event tables that hold names (junction, lane, route ids, kinds).
_NAME_COLUMNS = ("junction", "lane", "route_a", "route_b", "type", "kind")


def _read_csv(path: Path) -> pd.DataFrame:
    """A CSV this project wrote, refusing an empty, truncated or corrupt one with a clear ValueError."""
    text = path.read_text(encoding="utf-8", errors="replace")
    if not text.strip():
        raise ValueError(f"{path.name} is empty (not even a header)")
    if not text.endswith("\n"):
        raise ValueError(f"{path.name} is truncated (last line has no newline)")
    try:
        # Names stay text even where they look like numbers (a user's junction "1" is not 1.0).
        return pd.read_csv(path, dtype={c: str for c in _NAME_COLUMNS})
    except pd.errors.ParserError as err:
        raise ValueError(f"{path.name} is corrupt ({err})") from None


def read_events(path: str | os.PathLike) -> pd.DataFrame:
    """One collisions.csv, normalised (see the module docstring).

    Raises:
        ValueError: the file is empty, truncated (no final newline), or lacks
            ``episode``/``step``.
    """
    return normalise_events(_read_csv(Path(path)))


def _route_pair(a: pd.Series, b: pd.Series) -> np.ndarray:
    a = a.astype(object).fillna("?").astype(str)
    b = b.astype(object).fillna("?").astype(str)
    return np.where(a <= b, a + " + " + b, b + " + " + a)


def normalise_conflicts(conflicts: pd.DataFrame) -> pd.DataFrame:
    """Give a conflict table every column of :data:`CONFLICT_COLUMNS` plus ``location``
    (the junction, or ``road``), ``location_kind`` (``junction`` / ``road``) and ``route_pair``.

    Raises:
        ValueError: ``episode`` or ``step`` is missing.
    """
    out = _with_columns(conflicts, "conflicts", CONFLICT_COLUMNS, _CONFLICT_NUMERIC)
    junction = out["junction"].astype(object)
    on_junction = junction.notna() & (junction.astype(str) != "")
    out["location_kind"] = np.where(on_junction, "junction", "road")
    out["location"] = np.where(on_junction, junction.astype(str), "road")
    out["route_pair"] = _route_pair(out["route_a"], out["route_b"])
    return out


def read_conflicts(path: str | os.PathLike) -> pd.DataFrame:
    """One conflicts.csv, normalised (:func:`normalise_conflicts`); errors as :func:`read_events`."""
    return normalise_conflicts(_read_csv(Path(path)))


def collisions_per_episode(events: pd.DataFrame, episodes: pd.DataFrame | None = None,
                           count: str = "collisions") -> pd.DataFrame:
    """Collision events of each episode: columns ``episode, collisions``.

    Args:
        events: the events of one evaluation (one run on one env).
        episodes: that evaluation's episodes.csv (any frame with ``episode``), so
            that episodes without collisions count 0; without it only episodes with
            collisions appear. When it has the env's ``collisions`` metric, that is
            added as ``metric_collisions``, so missing events show up.
        count: the name of the counted things (``conflicts`` for SSM conflicts:
            columns ``conflicts`` and ``metric_conflicts``), also in the functions below.
    """
    counts = events.groupby("episode").size()
    if episodes is not None:
        counts = counts.reindex(sorted(set(pd.to_numeric(episodes["episode"])) | set(counts.index)), fill_value=0)
    out = counts.rename(count).rename_axis("episode").reset_index()
    out[count] = out[count].astype(int)
    if episodes is not None and count in episodes.columns:
        metric = pd.to_numeric(episodes[count], errors="coerce").groupby(pd.to_numeric(episodes["episode"])).sum()
        out[f"metric_{count}"] = out["episode"].map(metric)
    return out


def collisions_per_location(events: pd.DataFrame, count: str = "collisions") -> pd.DataFrame:
    """Collisions per junction (or lane): ``location, location_kind, collisions, episodes, share``.

    ``episodes`` counts the episodes with a collision there, ``share`` the fraction
    of all collisions; sorted by collisions, most first.
    """
    g = events.groupby(["location", "location_kind"], sort=True)
    out = pd.DataFrame({count: g.size(), "episodes": g["episode"].nunique()}).reset_index()
    out["share"] = out[count] / max(len(events), 1)
    return out.sort_values([count, "location"], ascending=[False, True], kind="stable", ignore_index=True)


def collisions_per_route_pair(events: pd.DataFrame, count: str = "collisions") -> pd.DataFrame:
    """Collisions per unordered pair of routes: ``route_pair, collisions, share``, most first."""
    out = events.groupby("route_pair", sort=True).size().rename(count).reset_index()
    out["share"] = out[count] / max(len(events), 1)
    return out.sort_values([count, "route_pair"], ascending=[False, True], kind="stable", ignore_index=True)


def collisions_per_step(events: pd.DataFrame, n_episodes: int | None = None, count: str = "collisions") -> pd.DataFrame:
    """Collisions per decision step of the episode: ``step, collisions, per_episode``.

    Args:
        n_episodes: episodes evaluated; ``per_episode`` = collisions / n_episodes
            (NaN without it). Steps without collisions between the first and the
            last step with one count 0.

    Raises:
        ValueError: ``n_episodes`` < 1.
    """
    if n_episodes is not None and (isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1):
        raise ValueError(f"n_episodes={n_episodes!r}: must be an integer >= 1 or None")
    counts = events.groupby("step").size()
    if len(counts):
        counts = counts.reindex(range(int(counts.index.min()), int(counts.index.max()) + 1), fill_value=0)
    out = counts.rename(count).rename_axis("step").reset_index()
    out[count] = out[count].astype(int)
    out["per_episode"] = out[count] / n_episodes if n_episodes else np.nan
    return out


def collision_stats(events: pd.DataFrame, episodes: pd.DataFrame | None = None,
                    count: str = "collisions") -> dict[str, pd.DataFrame]:
    """The event table and every aggregate of one evaluation, keyed by table name.

    Keys: ``events``, ``per_episode``, ``per_location``, ``per_route_pair``,
    ``per_step``. ``count="conflicts"`` for a conflict table (:func:`conflict_stats`).
    """
    n_ep = int(pd.to_numeric(episodes["episode"]).nunique()) if episodes is not None and len(episodes) else None
    return {
        "events": events,
        "per_episode": collisions_per_episode(events, episodes, count),
        "per_location": collisions_per_location(events, count),
        "per_route_pair": collisions_per_route_pair(events, count),
        "per_step": collisions_per_step(events, n_ep, count),
    }


def conflict_stats(conflicts: pd.DataFrame, episodes: pd.DataFrame | None = None) -> dict[str, pd.DataFrame]:
    """:func:`collision_stats` of a conflict table (columns named ``conflicts``)."""
    return collision_stats(conflicts, episodes, count="conflicts")


def export_collision_stats(stats: dict[str, pd.DataFrame], out_dir: str | os.PathLike, formats=(".csv", ".parquet"),
                           prefix: str = "collisions") -> dict[str, list[Path]]:
    """Write each table of :func:`collision_stats` as ``<prefix>_<name><ext>`` per format."""
    out = Path(out_dir)
    written: dict[str, list[Path]] = {}
    for name, frame in stats.items():
        written[name] = [write_table(frame, out / f"{prefix}_{name}{ext}") for ext in formats]
    return written


def conflicts_path(out_file: str | os.PathLike) -> Path:
    """Where :func:`export_collisions` puts the conflicts beside ``out_file``: ``<stem>_conflicts<ext>``."""
    out_file = Path(out_file)
    return out_file.with_name(f"{out_file.stem}_conflicts{out_file.suffix}")


def export_collisions(run_dir: str | os.PathLike, out_file: str | os.PathLike, eval_env: str | None = None,
                      stats_dir: str | os.PathLike | None = None, checkpoint: str = "best") -> list[Path]:
    """Write every collision event of ``run_dir`` to ``out_file`` (CSV or Parquet by extension),
    and its SSM conflicts, where it has any, to :func:`conflicts_path` of it.

    Args:
        eval_env: keep only this evaluation env (default: all of the run's).
        checkpoint: the evaluations of the ``best`` checkpoint (``eval/``) or of
            the ``last`` (``eval-last/``).
        stats_dir: also write the aggregates of collisions and conflicts per
            episode, location, route pair and step there
            (``collisions_<table>`` / ``conflicts_<table>``, CSV and Parquet).

    Returns:
        The files written.

    Raises:
        ValueError: bad extension, ``run_dir`` holding several runs, a run
            without SUMO evaluations, or ``eval_env`` not among them.
    """
    from imanet_sumo.runs import load_config

    if not Path(run_dir).exists():  # (a run's config.json is taken as its run)
        load_config(run_dir)  # says it does not exist and what to give (read_runs speaks of folders of runs)
    infos = read_runs([run_dir])
    if not infos:
        load_config(run_dir)  # names what the folder is instead: no config.json
        raise FileNotFoundError(f"{str(run_dir)!r} holds no run that can be read (a failed.json, or a config.json "
                                "that is not a run's: see the warning above)")
    if len(infos) > 1:  # the stats pair each run's events with its own episodes
        raise ValueError(f"{str(run_dir)!r} holds {len(infos)} runs; export-collisions takes one run folder "
                         f"(e.g. {str(infos[0].path)!r})")
    eval_dir = eval_dir_name(checkpoint)
    sumo_evals = [p.name for info in infos for p in evaluation_folders(info.path, checkpoint, warn=False)
                  if split_env_id(p.name)[0] in SUMO_FAMILIES]  # load_collisions warns of a misfiled one
    if not sumo_evals:
        own = infos[0].env_id if infos and split_env_id(infos[0].env_id)[0] in SUMO_FAMILIES else None
        env = "" if own else " --env sumo-junction-<level>"  # a SUMO run evaluates on its own env by default
        raise ValueError(f"{str(run_dir)!r} has no SUMO evaluation of its {checkpoint} checkpoint "
                         f"({eval_dir}/sumo-*): nothing to export; run 'imanet-sumo evaluate {run_dir}{env} "
                         f"--checkpoint {checkpoint}' first")
    for info in infos:  # the export never replaces the evaluation files it reads
        for kept in (info.path / name for name in EVAL_DIRS.values()):
            for given in filter(None, (out_file, stats_dir)):
                if Path(given).resolve().is_relative_to(kept.resolve()):
                    raise ValueError(f"{str(given)!r} lies in {kept}, the run's own evaluations: "
                                     "export-collisions writes elsewhere")
    if eval_env is not None and eval_env not in sumo_evals:
        raise ValueError(f"{eval_env!r}: not a SUMO evaluation of {str(run_dir)!r}; "
                         f"it has {', '.join(sumo_evals)}")
    suffix = Path(out_file).suffix
    if suffix not in (".csv", ".parquet"):
        raise ValueError(f"out file {str(out_file)!r}: extension {suffix!r}, must be .csv or .parquet")
    events, conflicts = load_collisions(infos, checkpoint), load_conflicts(infos, checkpoint)
    if eval_env is not None:
        events = events[events["eval_env"] == eval_env]
        conflicts = conflicts[conflicts["eval_env"] == eval_env]
    written = [write_table(events.reset_index(drop=True), out_file)]
    if len(conflicts):
        written.append(write_table(conflicts.reset_index(drop=True), conflicts_path(out_file)))
    if stats_dir is not None:
        for env in [eval_env] if eval_env else sumo_evals:
            folder = infos[0].path / eval_dir / env  # run_dir may name its config.json
            eps = pd.read_csv(folder / "episodes.csv") if (folder / "episodes.csv").is_file() else None
            for table, prefix, stats in ((events, "collisions", collision_stats),
                                         (conflicts, "conflicts", conflict_stats)):
                for paths in export_collision_stats(stats(table[table["eval_env"] == env], eps),
                                                    Path(stats_dir) / env, prefix=prefix).values():
                    written += paths
    return written


def plot_collision_map(
    net_file: str | os.PathLike,
    events: pd.DataFrame,
    path: str | os.PathLike,
    bin_m: float = 4.0,
    title: str | None = None,
    count: str = "collisions",
) -> Path:
    """Draw the SUMO network (lane shapes from ``net_file``) with a heatmap of collision places
    (``count="conflicts"``: of SSM conflicts).

    Args:
        net_file: a ``.net.xml`` (read with sumolib, internal lanes included).
        events: collision events with ``x``, ``y`` in network coordinates; rows
            without coordinates are left out (the title counts them).
        bin_m: side of a heatmap hexagon, metres.

    Raises:
        ValueError: ``net_file`` does not exist or ``bin_m`` <= 0.
    """
    import sumolib

    if not Path(net_file).is_file():
        raise ValueError(f"net_file {str(net_file)!r} does not exist")
    if not (isinstance(bin_m, (int, float)) and bin_m > 0):
        raise ValueError(f"bin_m={bin_m!r}: must be a number > 0")
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    (xmin, ymin), (xmax, ymax) = net.getBBoxXY()
    # Pad by a bin so that a network flat in one direction still has an area.
    xmin, ymin, xmax, ymax = xmin - bin_m, ymin - bin_m, xmax + bin_m, ymax + bin_m
    fig = new_figure(6.5, 6.0)
    ax = fig.subplots()
    for node in net.getNodes():
        shape = node.getShape()
        if len(shape) >= 3:
            ax.fill(*zip(*shape), color="0.85", lw=0, zorder=1)
    for edge in net.getEdges(withInternal=True):
        internal = edge.getFunction() == "internal"
        for lane in edge.getLanes():
            xs, ys = zip(*lane.getShape())
            ax.plot(xs, ys, color="0.6" if internal else "0.3", lw=0.8 if internal else 1.6, zorder=2)
    pts = events[["x", "y"]].apply(pd.to_numeric, errors="coerce").dropna() if len(events) else pd.DataFrame(columns=["x", "y"])
    if len(pts):
        gridsize = (max(1, round((xmax - xmin) / bin_m)), max(1, round((ymax - ymin) / bin_m)))
        hb = ax.hexbin(pts["x"], pts["y"], gridsize=gridsize, extent=(xmin, xmax, ymin, ymax), mincnt=1,
                       cmap="inferno_r", alpha=0.85, zorder=3)
        fig.colorbar(hb, ax=ax, label=f"{count} per hexagon", shrink=0.8)
        if len(pts) <= 100:  # a few events: mark each; many would hide the heatmap
            ax.scatter(pts["x"], pts["y"], s=8, marker="x", color="k", lw=0.8, zorder=4)
    ax.set_aspect("equal")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    dropped = len(events) - len(pts)
    note = f", {dropped} without position" if dropped else ""
    ax.set_title(title or f"{Path(net_file).name}: {len(pts)} {count}{note}")
    return save_figure(fig, path)
