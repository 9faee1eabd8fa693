"""A report folder from run folders: the paper tables, curves, collisions, attention.

:func:`build_report` writes, under ``out_dir``::

    index.md                       everything below, linked relatively
    final.csv                      per-run final values (analysis.tables.final_metrics)
    evaluation.csv                 evaluation summary per run and eval env
    evaluation_over_seeds.csv      the same, mean ± std over seeds per agent and setting
    evaluation_matrix.csv          success, train env x eval env (when several eval envs)
    tables/table{1,3,4,5}.{md,tex,csv}
    paired.csv                     success of agent A - agent B by seed, in points (analysis.paired;
                                   written where at least two agents or settings pair; the last
                                   checkpoint's evaluations pair as basis ``eval-last``)
    checkpoints.csv                best against last checkpoint per agent and setting, over the runs
                                   evaluated of both (``eval/`` and ``eval-last/``; written where any are)
    figures/curves_<env_id>.png    learning curves per training env
    figures/curves_<env_id>.csv    the numbers behind them (analysis.curves.learning_curve_table)
    figures/collisions_<run>_<env>.png, figures/conflicts_<run>_<env>.png,
    figures/attention_<run>_<env>.png
    collisions/<run>/<env>/{collisions,conflicts}_<table>.{csv,parquet}
    attention/<run>/<env>/attention_by_{distance,junction}.csv

Every table carries each run's trainer ``setting`` (:mod:`analysis.runs`), and
groups by it: runs of one agent with different settings are never averaged
together. Runs or files that cannot be read are skipped with a warning and listed
in the index. Every file is written atomically; index.md last.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import attention as att
from analysis import collisions as col
from analysis._io import write_table, write_text
from analysis.curves import _check_smooth, learning_curve_table, line_label, plot_learning_curves
from analysis.paired import paired_differences
from analysis.runs import (NETWORK_FAMILY, SUMO_FAMILIES, BrokenRunWarning, evaluated_net_file,
                           evaluation_folders, load_episodes, load_runs, runs_at, short_overrides, split_env_id)
from analysis.tables import _check_k, display_name, final_metrics, paper_tables

#: The basis of a final value from an evaluation of the last checkpoint (``eval-last/``).
LAST_BASIS = "eval-last"
#: A file every report folder holds: a folder with it was written by this tool and may be replaced.
REPORT_MARKER = ".imanet-sumo-report"
#: Everything a report folder may hold (reports older than the marker are told by this).
REPORT_ENTRIES = frozenset({REPORT_MARKER, "index.md", "final.csv", "evaluation.csv", "evaluation_matrix.csv",
                            "evaluation_over_seeds.csv", "paired.csv", "checkpoints.csv", "tables", "figures", "collisions", "attention"})


def is_report_folder(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a report this tool wrote: it holds the marker, or (a report
    from before the marker) an ``index.md`` and nothing a report does not write."""
    path = Path(path)
    if (path / REPORT_MARKER).is_file():
        return True
    names = {p.name for p in path.iterdir()}
    return "index.md" in names and names <= REPORT_ENTRIES


#: episodes.csv columns summarised in the evaluation table, when present.
EVAL_METRICS = ("success", "steps", "avg_reward", "collisions", "grid_collisions", "conflicts", "cars_completed",
                "travel_steps", "mean_speed", "hard_brakes", "throughput")


def markdown_table(frame: pd.DataFrame, digits: int = 3) -> str:
    """A GitHub markdown table of ``frame`` (index left out), floats to ``digits`` significant digits."""

    def fmt(v) -> str:
        if isinstance(v, (float, np.floating)):
            return "—" if not np.isfinite(v) else f"{v:.{digits}g}"
        return "—" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v).replace("|", "\\|")

    head = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(fmt(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def _run_labels(runs: list[str]) -> dict[str, str]:
    """Short unique file-name-safe labels: the folder name (a ``seed-S`` folder with the two
    above it, ``ENV-AGENT-seed-S`` as train and sweeps lay runs out), and one more part of
    every path until no two labels clash."""
    paths = [Path(r) for r in runs]
    extra = [2 if re.fullmatch(r"seed-\d+", p.name) else 0 for p in paths]
    for depth in range(1, 64):
        labels = ["".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in "-".join(p.parts[-(depth + e):]))
                  for p, e in zip(paths, extra)]
        if len(set(labels)) == len(labels):
            break
    else:  # paths that differ only in characters a file name cannot hold: a hash tells them apart
        labels = [lab if labels.count(lab) == 1 else f"{lab}-{hashlib.sha1(r.encode()).hexdigest()[:6]}"
                  for lab, r in zip(labels, runs)]
    return dict(zip(runs, labels))


def _net_file(level: str | None, net_files: dict[str, str | os.PathLike] | None) -> Path | None:
    if not level:
        return None
    if net_files is not None:
        return Path(net_files[level]) if level in net_files else None
    try:
        import networks

        return networks.network_files(level)["net"]
    except (ImportError, ValueError, FileNotFoundError):
        return None


def evaluation_summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """Mean of :data:`EVAL_METRICS` per run and eval env, with the episode count (and the run's setting)."""
    keys = ["run", "agent", "setting", "seed", "train_env", "eval_env"]
    metrics = [m for m in EVAL_METRICS if m in episodes.columns]
    if episodes.empty:
        return pd.DataFrame(columns=[*keys, "episodes", *metrics])
    g = episodes.groupby(keys, sort=True)
    out = g[metrics].mean()
    out.insert(0, "episodes", g.size())
    return out.reset_index()


def evaluation_over_seeds(episodes: pd.DataFrame, greedy: pd.DataFrame | None = None) -> pd.DataFrame:
    """Mean and sample std over runs (seeds) of each run's mean of :data:`EVAL_METRICS`, per
    agent, setting, training env and overrides, and evaluation env (columns ``<m>`` and ``<m>_std``),
    from sampled actions; with ``greedy`` (the greedy replays, ``load_episodes(..., actions="greedy")``)
    also ``success_greedy`` and ``success_greedy_std``, over the runs that have a replay."""
    keys = ["agent", "setting", "train_env", "overrides", "eval_env"]
    metrics = [m for m in EVAL_METRICS if m in episodes.columns]
    if episodes.empty:
        return pd.DataFrame(columns=[*keys, "runs", *metrics])

    def over(frame: pd.DataFrame, names: list[str]) -> tuple[pd.DataFrame, pd.Series]:
        per_run = frame.groupby([*keys, "run"], sort=True)[names].mean().reset_index()
        g = per_run.groupby(keys, sort=True)
        stats = pd.concat([g[names].mean(), g[names].std(ddof=1).add_suffix("_std")], axis=1)
        return stats[[c for m in names for c in (m, f"{m}_std")]], g.size()

    out, count = over(episodes, metrics)
    out.insert(0, "runs", count)
    if greedy is not None and not greedy.empty and "success" in greedy.columns:
        replay, _ = over(greedy, ["success"])
        out = out.join(replay.rename(columns={"success": "success_greedy", "success_std": "success_greedy_std"}))
    return out.reset_index()


def _over_seeds_markdown(table: pd.DataFrame) -> pd.DataFrame:
    shown = table[["agent", "setting", "train_env", "overrides", "eval_env", "runs"]].copy()
    shown["overrides"] = shown["overrides"].map(short_overrides)
    for m in ("success", "success_greedy", "collisions", "conflicts", "throughput", "cars_completed", "hard_brakes"):
        if m in table:
            shown[m] = [("" if pd.isna(a) else f"{a:.3g}" + ("" if pd.isna(b) else f" ± {b:.2g}"))
                        for a, b in zip(table[m], table[f"{m}_std"])]
    return shown


def evaluation_matrix(episodes: pd.DataFrame, metric: str = "success") -> pd.DataFrame:
    """Train env x eval env: mean over runs of each run's mean ``metric``, one block per agent and setting.

    Returns:
        Rows ``(agent, setting, train_env, overrides)`` (the env overrides a run
        was trained with, canonical JSON: runs with other overrides, such as
        ``obs_speed``, are other experiments), columns the eval envs, NaN where a
        run trained there was not evaluated there; plus a ``runs`` column (runs per row).

    Raises:
        ValueError: ``metric`` is not an episodes.csv column.
    """
    if metric not in episodes.columns:
        raise ValueError(f"metric {metric!r} is not an episodes column; columns: {', '.join(map(str, episodes.columns))}")
    rows = ["agent", "setting", "train_env", "overrides"]  # different settings are different rows, never averaged
    per_run = episodes.groupby([*rows, "eval_env", "run"], sort=True)[metric].mean().reset_index()
    matrix = per_run.pivot_table(index=rows, columns="eval_env", values=metric, aggfunc="mean")
    matrix.columns.name = None
    matrix["runs"] = per_run.groupby(rows)["run"].nunique()
    return matrix


def build_report(
    run_paths,
    out_dir: str | os.PathLike,
    k: int = 10,
    smooth: int = 1,
    net_files: dict[str, str | os.PathLike] | None = None,
) -> Path:
    """Write the report of the runs at ``run_paths`` into ``out_dir``; return ``index.md``.

    Args:
        run_paths: run folders or folders holding them, or the runs
            :func:`analysis.runs.read_runs` returned (see :func:`analysis.runs.load_runs`).
        out_dir: the report folder (created; files in it are replaced).
        k: last epochs averaged for a run's final value when it has no evaluation.
        smooth: rolling window of the learning curves, in epochs.
        net_files: ``.net.xml`` per Traffic Junction level for the collision maps;
            default the shipped networks (:func:`networks.network_files`).

    Raises:
        ValueError: no readable run at ``run_paths``, or bad ``k`` / ``smooth``.
    """
    k, smooth = _check_k(k), _check_smooth(smooth)  # before reading anything
    out = Path(out_dir)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BrokenRunWarning)
        infos = runs_at(run_paths)  # once: every loader reads the same runs
        runs = load_runs(infos)
        episodes = load_episodes(infos)
        greedy = load_episodes(infos, actions="greedy")
        last = load_episodes(infos, checkpoint="last")
        events = col.load_collisions(infos)
    skipped: list[str] = []
    for w in caught:  # a misfiled evaluation meets several loaders: pass each skip on once, list it in the index
        if str(w.message) in skipped:
            continue
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if issubclass(w.category, BrokenRunWarning):
            skipped.append(str(w.message))
    if runs.empty:
        raise ValueError(f"no readable run folder under {run_paths!r}" + (f" ({len(skipped)} skipped)" if skipped else ""))

    labels = _run_labels(sorted(runs["run"].unique()))
    md = ["# Report", ""]
    md.append(f"{runs['run'].nunique()} runs, {runs['env_id'].nunique()} training envs, "
              f"{len(episodes)} evaluation episodes, {len(events)} collision events.")
    md.append("")

    final = final_metrics(runs, episodes, k=k)
    final_out = final.assign(run=final["run"].map(labels))
    write_table(final_out, out / "final.csv")

    shown = ["run", "env_id", "agent", "setting", "seed", "epochs", "basis", "n", "success", "steps", "reward"]
    md += ["## Runs", "", markdown_table(final_out[shown]),
           "Per-run final values: [final.csv](final.csv).", ""]

    md += ["## Paper tables", ""]
    empty = []
    for key, table in paper_tables(final, k=k).items():
        files = table.write(out / "tables")
        links = ", ".join(f"[{ext}](tables/{p.name})" for ext, p in files.items())
        if (table.cells.query("source == 'ours'")["n_seeds"] > 0).any():
            md += [table.to_markdown(), f"Files: {links}.", ""]
        else:
            empty.append(f"{key} ({links})")
    if empty:
        md += ["Tables without any of our runs yet: " + "; ".join(empty) + ".", ""]

    # The last checkpoint's evaluations (where runs have them) pair and compare on their own basis.
    final_last = final_metrics(runs, last, k=k, basis="eval").assign(basis=LAST_BASIS)
    md += _paired_section(pd.concat([final, final_last], ignore_index=True) if len(final_last) else final, out)
    md += _checkpoints_section(final, final_last, out)

    md += ["## Learning curves", ""]
    for env_id in sorted(runs["env_id"].unique()):
        try:
            table = learning_curve_table(runs, env_id, smooth=smooth)
        except ValueError as err:
            md += [f"- {env_id}: no curves ({err}).", ""]
            continue
        png = plot_learning_curves(runs, env_id, out / "figures" / f"curves_{env_id}.png", smooth=smooth, table=table)
        numbers = write_table(table, png.with_suffix(".csv"))
        md += [f"### {env_id}", "", f"![learning curves of {env_id}](figures/{png.name})", "",
               f"Numbers: [{numbers.name}](figures/{numbers.name}).", ""]

    if not episodes.empty:
        summary = evaluation_summary(episodes)
        summary = summary.assign(run=summary["run"].map(labels),
                                 agent=summary["agent"].map(display_name))
        write_table(summary, out / "evaluation.csv")
        md += ["## Evaluation", "", "Mean per evaluation episode, by run and evaluation env "
               "(the best checkpoint's evaluations, `eval/`; this section and the collision and attention "
               "ones below are all of the best checkpoint).", "",
               markdown_table(summary), "File: [evaluation.csv](evaluation.csv).", ""]
        over = evaluation_over_seeds(episodes, greedy)
        over["agent"] = over["agent"].map(display_name)
        write_table(over, out / "evaluation_over_seeds.csv")
        md += ["Over seeds: mean ± sample std of the runs' means, per agent, training env and overrides, "
               "and evaluation env; sampled actions, and `success_greedy` for the same episodes replayed "
               "with each agent's most likely action (runs evaluated with a replay); an evaluation env "
               "ending in `+greedy` (`evaluate --greedy`) was played with greedy actions only.", "",
               markdown_table(_over_seeds_markdown(over)),
               "File: [evaluation_over_seeds.csv](evaluation_over_seeds.csv).", ""]
        if episodes["eval_env"].nunique() > 1:
            matrix = evaluation_matrix(episodes, "success").reset_index()
            matrix["agent"] = matrix["agent"].map(display_name)
            write_table(matrix, out / "evaluation_matrix.csv")
            md += ["Success rate, training env (rows) x evaluation env (columns), mean over runs:", "",
                   markdown_table(matrix), "File: [evaluation_matrix.csv](evaluation_matrix.csv).", ""]

    md += _collision_section(episodes, labels, out, net_files)

    md += _attention_section(labels, out)

    if skipped:
        md += ["## Skipped", "", *[f"- {s}" for s in skipped], ""]
    write_text(out / REPORT_MARKER, "written by imanet-sumo report; this folder is replaced whole on the next run\n")
    return write_text(out / "index.md", "\n".join(md))


def _mean_std(mean: float, std: float, signed: bool = False) -> str:
    """``91.3 ± 2.4`` (``+3.2 ± 3.4`` signed), one decimal, without the spread where there is none."""
    return f"{mean:{'+' if signed else ''}.1f}" + ("" if pd.isna(std) else f" ± {std:.1f}")


def _paired_section(final: pd.DataFrame, out: Path) -> list[str]:
    # success in percentage points, as the tables show it
    scaled = final.assign(success_pct=100 * pd.to_numeric(final["success"], errors="coerce"))
    pairs = paired_differences(scaled, "success_pct", digits=1)
    if pairs.empty:
        (out / "paired.csv").unlink(missing_ok=True)  # a sweep rewrites its report folder in place
        return []
    write_table(pairs, out / "paired.csv")
    shown = pd.DataFrame({
        "env_id": pairs["env_id"], "overrides": pairs["overrides"].map(short_overrides), "basis": pairs["basis"],
        "epochs": pairs["epochs"],
        "A - B": [f"{line_label(a, sa)} - {line_label(b, sb)}" for a, sa, b, sb in
                  zip(pairs["a_agent"], pairs["a_setting"], pairs["b_agent"], pairs["b_setting"])],
        "seeds": pairs["seeds"],
        "difference": [_mean_std(m, d, signed=True) for m, d in zip(pairs["mean"], pairs["std"])],
        "per seed": pairs["per_seed"],
        "A ahead, behind": [f"{a}, {b} of {n}" for a, b, n in zip(pairs["ahead"], pairs["behind"], pairs["n_seeds"])],
    })
    return ["## Paired differences by seed", "",
            "Success (percentage points) of agent A minus agent B, seed by seed, over the seeds both have; "
            "mean ± sample std of the differences, and on how many seeds A is ahead and behind. Paired are "
            "runs of one training env, env overrides, trainer settings (epochs included), basis (evaluation "
            "on the training env of the best checkpoint, `eval`, or of the last, `eval-last`, or progress) and "
            "length trained: a pair differs in its agent, model "
            "options, reward or arrival curriculum (the reward counts with the agent: CommNet's own is the "
            "team mean).", "",
            markdown_table(shown), "File: [paired.csv](paired.csv).", ""]


def checkpoint_comparison(final: pd.DataFrame, final_last: pd.DataFrame) -> pd.DataFrame:
    """Success of the best checkpoint against the last, per agent and setting, over the runs
    evaluated of both on their own env (``final_metrics`` rows of basis ``eval`` and
    :data:`LAST_BASIS`), in percent.

    The best checkpoint is the epoch of highest training success (with an arrival
    curriculum, among the epochs at the env's own rate), a maximum over many
    noisy estimates, so its evaluation is biased upward, and it hides a policy that
    collapsed after it; the last checkpoint is where training ended.

    Returns:
        One row per ``(env_id, overrides, train, epochs, agent, setting)``: ``runs``,
        ``best``/``best_std``, ``last``/``last_std`` (mean and sample std over runs),
        ``last_minus_best``/``last_minus_best_std`` (run by run) and ``last_below``
        (runs whose last checkpoint scores below their best).
    """
    keys = ["env_id", "overrides", "train", "epochs", "agent", "setting"]
    columns = [*keys, "runs", "best", "best_std", "last", "last_std", "last_minus_best", "last_minus_best_std",
               "last_below"]
    best = final[final["basis"] == "eval"]
    if best.empty or final_last.empty:
        return pd.DataFrame(columns=columns)
    both = best.merge(final_last[["run", "success"]], on="run", suffixes=("", "_last"))
    both = both.assign(best=100 * pd.to_numeric(both["success"], errors="coerce"),
                       last=100 * pd.to_numeric(both["success_last"], errors="coerce"),
                       setting=both["setting"].fillna(""), overrides=both["overrides"].fillna(""))
    both["last_minus_best"] = both["last"] - both["best"]
    rows = []
    for group, frame in both.groupby(keys, sort=True, dropna=False):
        row = dict(zip(keys, group), runs=len(frame))
        for m in ("best", "last", "last_minus_best"):
            row[m] = float(frame[m].mean())
            row[f"{m}_std"] = float(frame[m].std(ddof=1)) if len(frame) > 1 else np.nan
        row["last_below"] = int((frame["last_minus_best"] < 0).sum())
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


def _checkpoints_section(final: pd.DataFrame, final_last: pd.DataFrame, out: Path) -> list[str]:
    table = checkpoint_comparison(final, final_last)
    if table.empty:
        (out / "checkpoints.csv").unlink(missing_ok=True)  # a sweep rewrites its report folder in place
        return []
    write_table(table, out / "checkpoints.csv")
    shown = pd.DataFrame({
        "env_id": table["env_id"], "overrides": table["overrides"].map(short_overrides), "epochs": table["epochs"],
        "agent": [line_label(a, st) for a, st in zip(table["agent"], table["setting"])], "runs": table["runs"],
        "best": [_mean_std(m, d) for m, d in zip(table["best"], table["best_std"])],
        "last": [_mean_std(m, d) for m, d in zip(table["last"], table["last_std"])],
        "last - best": [_mean_std(m, d, signed=True)
                        for m, d in zip(table["last_minus_best"], table["last_minus_best_std"])],
        "last below best": [f"{b} of {n}" for b, n in zip(table["last_below"], table["runs"])],
    })
    return ["## Best and last checkpoint", "",
            "Success (%) of each run's best checkpoint (the epoch of highest training success) and of its "
            "last (where training ended), over the runs evaluated of both (the same episodes where one "
            "evaluation setting made both, as a sweep's `checkpoints = [\"best\", \"last\"]` does). "
            "The best is a maximum over many noisy epochs, so it reads high, and it hides a collapse after "
            "it; the last shows what training holds at its end.", "",
            markdown_table(shown), "File: [checkpoints.csv](checkpoints.csv).", ""]


def _collision_section(episodes, labels, out: Path, net_files) -> list[str]:
    md: list[str] = []
    for run, label in labels.items():
        for folder in evaluation_folders(run, "best", warn=False):  # load_collisions has warned of the others
            eval_env, path = folder.name, folder / col.COLLISIONS_FILE
            if path.is_file():
                try:
                    ev = col.read_events(path)
                except ValueError:
                    continue  # load_collisions has already warned about it
            elif split_env_id(eval_env)[0] in SUMO_FAMILIES and (folder / "episodes.csv").is_file():
                # the evaluator writes no collisions.csv for an evaluation without collision events
                ev = col.normalise_events(pd.DataFrame(columns=list(col.REQUIRED_EVENTS)))
            else:
                continue
            if not md:
                md += ["## Collisions", ""]
            eps = episodes[(episodes["run"] == run) & (episodes["eval_env"] == eval_env)] if not episodes.empty else None
            stats = col.collision_stats(ev, eps if eps is not None and len(eps) else None)
            rel = Path("collisions") / label / eval_env
            col.export_collision_stats(stats, out / rel)
            per_ep = stats["per_episode"]
            n_ep = len(per_ep)
            md += [f"### {label} on {eval_env}", "",
                   f"{len(ev)} collisions in {n_ep} episodes"
                   + (f" ({len(ev) / n_ep:.3g} per episode)." if n_ep else "."), ""]
            if "metric_collisions" in per_ep and per_ep["metric_collisions"].sum() != len(ev):
                md += [f"**Warning:** episodes.csv counts {per_ep['metric_collisions'].sum():g} collisions, "
                       f"but {len(ev)} events are in {col.COLLISIONS_FILE}: the event table is incomplete.", ""]
            if len(ev):
                md += ["Per junction / lane:", "", markdown_table(stats["per_location"]),
                       "Per route pair (top 10):", "", markdown_table(stats["per_route_pair"].head(10))]
            md.append("Tables (CSV and Parquet): " + ", ".join(
                f"[{name}]({(rel / f'collisions_{name}.csv').as_posix()})" for name in stats) + ".")
            md.append("")
            net = _net_file(split_env_id(eval_env)[1], net_files)
            if split_env_id(eval_env)[0] == NETWORK_FAMILY:
                evaluated = evaluated_net_file(folder)
                net = Path(evaluated) if evaluated else None
            if net is not None and len(ev) and importlib.util.find_spec("sumolib") is None:
                md += ["No collision map: sumolib (the `sumo` extra) is not installed.", ""]
            elif net is not None and net.is_file() and len(ev):
                png = col.plot_collision_map(net, ev, out / "figures" / f"collisions_{label}_{eval_env}.png",
                                             title=f"{label} on {eval_env}: {len(ev)} collisions")
                md += [f"![collision map of {label} on {eval_env}](figures/{png.name})", ""]
            md += _conflicts_part(folder, label, eval_env, eps, out, rel, net)
    return md


def _conflicts_part(folder: Path, label: str, eval_env: str, eps, out: Path, rel: Path, net) -> list[str]:
    """The SSM conflicts of one evaluation: per episode, per junction, a heatmap beside the collision map."""
    path = folder / col.CONFLICTS_FILE
    if not path.is_file():
        return []
    try:
        conflicts = col.read_conflicts(path)
    except ValueError as err:
        warnings.warn(f"skipping {str(path)!r}: {err}", BrokenRunWarning, stacklevel=2)
        return [f"SSM conflicts not read: {err}", ""]
    stats = col.conflict_stats(conflicts, eps if eps is not None and len(eps) else None)
    col.export_collision_stats(stats, out / rel, prefix="conflicts")
    n_ep = len(stats["per_episode"])
    md = [f"SSM conflicts (near misses): {len(conflicts)} in {n_ep} episodes"
          + (f" ({len(conflicts) / n_ep:.3g} per episode)." if n_ep else "."), ""]
    if len(conflicts):
        md += ["Conflicts per junction / road:", "", markdown_table(stats["per_location"])]
    md.append("Tables (CSV and Parquet): " + ", ".join(
        f"[{name}]({(rel / f'conflicts_{name}.csv').as_posix()})" for name in stats) + ".")
    md.append("")
    if net is not None and net.is_file() and len(conflicts) and importlib.util.find_spec("sumolib") is not None:
        png = col.plot_collision_map(net, conflicts, out / "figures" / f"conflicts_{label}_{eval_env}.png",
                                     title=f"{label} on {eval_env}: {len(conflicts)} SSM conflicts", count="conflicts")
        md += [f"![conflict map of {label} on {eval_env}](figures/{png.name})", ""]
    return md


def _attention_section(labels, out: Path) -> list[str]:
    md: list[str] = []
    for run, label in labels.items():
        for path in (f / att.ATTENTION_FILE for f in evaluation_folders(run, "best", att.ATTENTION_FILE, warn=False)):
            eval_env = path.parent.name
            try:
                data = att.flatten_attention(att.load_attention(path))
                level = split_env_id(eval_env)[1]
                pairs = att.attention_pairs(
                    data["weights"], data["alive"], data["positions"], data["junction"],
                    data["episode"], data["cells"], level=level,
                )
            except ValueError as err:
                warnings.warn(f"skipping {str(path)!r}: {err}", BrokenRunWarning, stacklevel=2)
                md += [] if md else ["## Attention", ""]
                md += [f"- attention of {label} on {eval_env} not drawn: {err}", ""]
                continue
            if not md:
                md += ["## Attention", ""]
            rel = Path("attention") / label / eval_env
            by_d = att.attention_by_distance(pairs)
            by_j = att.attention_by_junction(pairs)
            write_table(by_d, out / rel / "attention_by_distance.csv")
            write_table(by_j, out / rel / "attention_by_junction.csv")
            png = att.plot_attention(pairs, out / "figures" / f"attention_{label}_{eval_env}.png",
                                     title=f"attention of {label} on {eval_env}")
            md += [f"### {label} on {eval_env}", "", f"![attention of {label}](figures/{png.name})", "",
                   markdown_table(by_j), f"Tables: [by distance]({(rel / 'attention_by_distance.csv').as_posix()}), "
                   f"[by junction]({(rel / 'attention_by_junction.csv').as_posix()}).", ""]
    return md
