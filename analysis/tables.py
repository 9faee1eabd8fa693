"""The paper's result tables (Tables 1, 3, 4, 5) from our runs, beside the paper's numbers.

A run's *final* value of a metric is, by default (``basis="auto"``), the mean over
its evaluation episodes on its own training env when ``eval/<env_id>/episodes.csv``
exists, and otherwise the mean of its last ``k`` epochs of ``progress.csv`` (with an
arrival curriculum, of those at the env's own rate, from ``curriculum_end`` on). A
table cell is the mean ± sample std (ddof 1) of the final values over the runs
(seeds) of one env, agent and trainer setting (:mod:`analysis.runs`) trained
without env overrides; a run with overrides is another task and is left out (the
caption counts them). An agent whose runs differ in their settings gets one row
per setting, labelled e.g. "CommNet (reward_mode=team)", so that different
experiments are never averaged into one cell. Success rates are shown
in percent, as in the paper. Each caption says which basis gave the cells and how
many seeds and epochs they rest on; a cell with no runs shows "—". Agents the
paper's table lacks (IC3Net, TarMAC; CommNet in Table 1) get rows below its agents
where they have runs.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._io import write_table, write_text
from imanet_sumo.agent_info import AGENT_INFO
from imanet_sumo.runs import TRAIN_OPTIONAL

MISSING = "—"
BASES = ("auto", "progress", "eval")
AGENT_NAMES = {name: info.display for name, info in AGENT_INFO.items()}


@dataclass(frozen=True)
class TableSpec:
    """The layout of one paper table.

    Attributes:
        key: file stem, e.g. ``"table3"``.
        title: the paper's caption (shortened).
        metric: ``"success"`` (shown in %) or ``"steps"``.
        groups: column groups as ``(label, env family)``; the env id of a cell is
            ``f"{family}-{scenario}"``.
        scenarios: ``(scenario, header label)`` in column order, in every group.
        agents: the paper's rows, as agent keys of the run configs (``nc``, ``commnet``...);
            every other agent of ``AGENT_INFO`` gets a row below them where it has runs,
            and an agent with runs of several settings gets a row per setting.
        paper: the paper's ``(mean, std)`` per ``(agent, scenario)``, in the units
            shown (percent for success); it sits in the first group only.
        decimals: digits of the mean and of the std.
    """

    key: str
    title: str
    metric: str
    groups: tuple[tuple[str, str], ...]
    scenarios: tuple[tuple[str, str], ...]
    agents: tuple[str, ...]
    paper: dict[tuple[str, str], tuple[float, float]]
    decimals: tuple[int, int] = (1, 1)


# Numbers from the IMANet paper ("Cooperative Multi-agent Attentional Communication for
# Large-scale Task Space"), Tables 1, 3, 4 and 5.
TABLES: dict[str, TableSpec] = {
    "table1": TableSpec(
        "table1",
        "Table 1: success rate (%) in three density levels of Predator-Prey (10×10, T_max 40)",
        "success",
        (("Predator-Prey", "predator-prey"),),
        (("sparse", "sparse (6 agents)"), ("normal", "normal (8 agents)"), ("crowded", "crowded (10 agents)")),
        ("nc", "imanet"),
        {
            ("nc", "sparse"): (83.3, 0.9), ("nc", "normal"): (83.4, 0.8), ("nc", "crowded"): (81.3, 0.5),
            ("imanet", "sparse"): (90.3, 0.8), ("imanet", "normal"): (86.8, 0.8), ("imanet", "crowded"): (82.7, 0.8),
        },
    ),
    "table3": TableSpec(
        "table3",
        "Table 3: success rate (%) of Predator-Prey at three sizes",
        "success",
        (("Predator-Prey", "predator-prey"),),
        (("small", "small (4×4, 3 agents)"), ("medium", "medium (8×8, 5 agents)"), ("large", "large (15×15, 8 agents)")),
        ("commnet", "nc", "imanet"),
        {
            ("commnet", "small"): (99.0, 0.9), ("commnet", "medium"): (86.6, 10.0), ("commnet", "large"): (49.0, 0.4),
            ("nc", "small"): (98.0, 0.6), ("nc", "medium"): (92.6, 0.5), ("nc", "large"): (43.9, 6.9),
            ("imanet", "small"): (99.9, 0.1), ("imanet", "medium"): (99.0, 0.9), ("imanet", "large"): (67.3, 6.0),
        },
    ),
    "table4": TableSpec(
        "table4",
        "Table 4: average steps to complete a Predator-Prey episode at three sizes",
        "steps",
        (("Predator-Prey", "predator-prey"),),
        (("small", "small (4×4, 3 agents)"), ("medium", "medium (8×8, 5 agents)"), ("large", "large (15×15, 8 agents)")),
        ("commnet", "nc", "imanet"),
        {
            ("commnet", "small"): (4.1, 0.01), ("commnet", "medium"): (18.1, 0.13), ("commnet", "large"): (74.7, 0.04),
            ("nc", "small"): (4.0, 0.00), ("nc", "medium"): (18.7, 0.04), ("nc", "large"): (73.9, 0.06),
            ("imanet", "small"): (4.0, 0.00), ("imanet", "medium"): (17.6, 0.03), ("imanet", "large"): (58.3, 0.09),
        },
        decimals=(1, 2),
    ),
    "table5": TableSpec(
        "table5",
        "Table 5: success rate (%) of Traffic Junction by training env, grid and SUMO (the paper's numbers are grid)",
        "success",
        (("grid", "grid-junction"), ("SUMO", "sumo-junction")),
        (("easy", "easy"), ("medium", "medium"), ("hard", "difficult (hard)")),
        ("commnet", "nc", "imanet"),
        {
            ("commnet", "easy"): (93.2, 2.5), ("commnet", "hard"): (53.4, 3.7),
            ("nc", "easy"): (74.0, 0.9), ("nc", "hard"): (50.3, 0.7),
            ("imanet", "easy"): (93.0, 5.2), ("imanet", "hard"): (68.3, 7.8),
        },
    ),
}


def int_at_least(value, name: str, what: str, minimum: int = 1, note: str = "") -> int:
    """``value`` as an int when it is an integer >= ``minimum``, else a ValueError naming it and ``what`` it is."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}={value!r}: {what} must be an integer >= {minimum}{note}")
    return int(value)


def _check_k(k: int) -> int:
    return int_at_least(k, "k", "the number of final epochs")


def display_name(agent: str) -> str:
    """An agent's name as the paper writes it (``"imanet"`` -> ``"IMANet"``); unknown names as they are."""
    return AGENT_NAMES.get(str(agent).lower(), str(agent))


def final_metrics(
    runs: pd.DataFrame,
    episodes: pd.DataFrame | None = None,
    k: int = 10,
    basis: str = "auto",
) -> pd.DataFrame:
    """One row per run: its final success, steps and reward.

    Args:
        runs: the frame of :func:`analysis.runs.load_runs`.
        episodes: the frame of :func:`analysis.runs.load_episodes` (or None).
        k: number of last epochs averaged when the basis is progress.csv (with an
            arrival curriculum, of those from ``curriculum_end`` on, at the env's own rate).
        basis: ``"auto"`` (evaluation episodes on the run's own env when there are
            any, else the last ``k`` epochs), ``"progress"`` or ``"eval"`` (runs
            without such episodes are then left out).

    Returns:
        Columns ``run, env_id, family, scenario, agent, setting, seed, overrides, train, model, success,
        steps, reward, basis`` (``"eval"`` or ``"progress"``), ``n`` (episodes or
        epochs averaged; 0, with NaN values, for a run on the progress basis that has
        not yet reached its ``curriculum_end``) and ``epochs`` (epochs the run trained).

    Raises:
        ValueError: bad ``k`` or ``basis``.
    """
    k = _check_k(k)
    if basis not in BASES:
        raise ValueError(f"basis={basis!r}: must be one of {', '.join(BASES)}")
    keys = ["run", "env_id", "family", "scenario", "agent", "setting", "seed", "overrides", "train", "model"]
    metrics = ["success", "steps", "reward"]
    columns = [*keys, *metrics, "basis", "n", "epochs"]
    if runs.empty:
        return pd.DataFrame(columns=columns)
    rows = []
    own_eval = {}
    if episodes is not None and not episodes.empty and basis != "progress":
        own = episodes[episodes["eval_env"] == episodes["train_env"]]
        own_eval = {run: frame for run, frame in own.groupby("run", sort=False)}
    for run, frame in runs.groupby("run", sort=True):
        frame = frame.sort_values("epoch")
        row = {key: frame[key].iloc[0] if key in frame else None for key in keys}  # "train", "model": newer frames only
        row["epochs"] = int(frame["epoch"].max())
        ev = own_eval.get(run)
        if ev is not None:
            source, used = "eval", ev
        elif basis == "eval":
            continue
        else:
            # with an arrival curriculum, only epochs at the env's own rate: the others are an easier task
            source, used = "progress", frame[frame["epoch"] >= _curriculum_end(row["train"])].tail(k)
        for m in metrics:
            # episodes.csv names the reward avg_reward (eq. 23); progress.csv names it reward
            name = "avg_reward" if source == "eval" and m == "reward" and "avg_reward" in used else m
            row[m] = float(pd.to_numeric(used[name], errors="coerce").mean()) if name in used else np.nan
        row.update(basis=source, n=len(used))
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


def curriculum_of(train) -> dict:
    """A run's arrival curriculum from its ``train`` column (JSON text): the keys of
    ``imanet_sumo.runs.TRAIN_OPTIONAL``, an absent one (or unreadable text) at its off value."""
    try:
        settings = json.loads(train)
    except (TypeError, ValueError):
        settings = {}
    settings = settings if isinstance(settings, dict) else {}
    return {k: settings.get(k, off) for k, off in TRAIN_OPTIONAL.items()}


def _curriculum_end(train) -> int:
    """The first epoch at the env's own arrival rate, from a run's ``train`` column (0: no curriculum)."""
    try:
        return int(curriculum_of(train)["curriculum_end"] or 0)
    except (TypeError, ValueError, OverflowError):
        return 0


@dataclass
class PaperTable:
    """One paper table filled with our numbers.

    Attributes:
        spec: its layout.
        cells: long form, one row per ``(agent, setting, group, scenario, source)``
            with ``source`` in ``ours``/``paper``, and ``mean, std, n_seeds``
            (NaN/0 where there are no runs); success in percent. The paper's
            numbers are repeated in every setting row of their agent.
        caption: what the cells are (basis, seeds, epochs, runs left out).
    """

    spec: TableSpec
    cells: pd.DataFrame
    caption: str

    def columns(self) -> list[tuple[str, str, str]]:
        """``(group, scenario, source)`` of each column, in order."""
        cols = []
        for gi, (group, _) in enumerate(self.spec.groups):
            for scenario, _ in self.spec.scenarios:
                cols.append((group, scenario, "ours"))
                if gi == 0:
                    cols.append((group, scenario, "paper"))
        return cols

    def rows(self) -> list[tuple[str, str]]:
        """``(agent, setting)`` of each row, in order (the spec's agents, then the others with runs;
        settings sorted)."""
        return list(self.cells[["agent", "setting"]].drop_duplicates().itertuples(index=False, name=None))

    def _cell(self, agent: str, setting: str, column: tuple[str, str, str]) -> str:
        group, scenario, source = column
        c = self.cells
        hit = c[(c.agent == agent) & (c.setting == setting) & (c.group == group) & (c.scenario == scenario)
                & (c.source == source)]
        if hit.empty or not np.isfinite(hit["mean"].iloc[0]):
            return MISSING
        mean, std = hit["mean"].iloc[0], hit["std"].iloc[0]
        dm, ds = self.spec.decimals
        if not np.isfinite(std):  # one seed: no spread to show
            return f"{mean:.{dm}f}"
        return f"{mean:.{dm}f} ± {std:.{ds}f}"

    def wide(self) -> pd.DataFrame:
        """The table as shown: rows = agents (one per setting), columns = (group, scenario, source), strings."""
        cols, rows = self.columns(), self.rows()
        data = [[self._cell(a, s, col) for col in cols] for a, s in rows]
        index = pd.Index([row_label(a, s) for a, s in rows], name="agent")
        return pd.DataFrame(data, index=index, columns=pd.MultiIndex.from_tuples(cols, names=["group", "scenario", "source"]))

    def _header(self, column: tuple[str, str, str]) -> str:
        group, scenario, source = column
        label = dict(self.spec.scenarios)[scenario]
        parts = ([group] if len(self.spec.groups) > 1 else []) + [label]
        return f"{' '.join(parts)} ({source})"

    def to_markdown(self) -> str:
        """A GitHub markdown table with the caption above it."""
        wide = self.wide()
        head = ["agent", *(self._header(c) for c in wide.columns)]
        lines = [f"**{self.spec.title}.** {self.caption}", "", "| " + " | ".join(head) + " |"]
        lines.append("|" + "|".join(["---"] + [":---:"] * len(wide.columns)) + "|")
        for agent, row in wide.iterrows():
            lines.append("| " + " | ".join([agent, *row.tolist()]) + " |")
        return "\n".join(lines) + "\n"

    def to_latex(self) -> str:
        """A LaTeX ``table`` (booktabs) with grouped column headers."""
        wide = self.wide()
        cols = list(wide.columns)

        def esc(text: str) -> str:
            for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#")):
                text = text.replace(a, b)
            return text.replace("×", r"$\times$").replace("±", r"$\pm$").replace("—", "---").replace("–", "--")

        def spans(level: int) -> list[tuple[str, int]]:
            out: list[tuple[str, int]] = []
            for c in cols:
                key = c[: level + 1]
                if out and out[-1][0] == key:
                    out[-1] = (key, out[-1][1] + 1)
                else:
                    out.append((key, 1))
            return out

        def cell(text: str) -> str:
            if text == MISSING:
                return "---"
            return "$" + text.replace(" ± ", r" \pm ") + "$"

        lines = [
            r"\begin{table}[t]",
            r"\centering",
            rf"\caption{{{esc(self.spec.title)}. {esc(self.caption)}}}",
            rf"\label{{tab:{self.spec.key}}}",
            r"\begin{tabular}{l" + "c" * len(cols) + "}",
            r"\toprule",
        ]
        if len(self.spec.groups) > 1:
            lines.append(" & " + " & ".join(rf"\multicolumn{{{n}}}{{c}}{{{esc(k[0])}}}" for k, n in spans(0)) + r" \\")
        scen = dict(self.spec.scenarios)
        lines.append(" & " + " & ".join(rf"\multicolumn{{{n}}}{{c}}{{{esc(scen[k[1]])}}}" for k, n in spans(1)) + r" \\")
        lines.append("Agent & " + " & ".join(c[2] for c in cols) + r" \\")
        lines.append(r"\midrule")
        for agent, row in wide.iterrows():
            lines.append(esc(agent) + " & " + " & ".join(cell(v) for v in row.tolist()) + r" \\")
        lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
        return "\n".join(lines) + "\n"

    def write(self, out_dir: str | os.PathLike) -> dict[str, Path]:
        """Write ``<key>.md``, ``<key>.tex`` and ``<key>.csv`` (the long ``cells``) into ``out_dir``."""
        out = Path(out_dir)
        return {
            "md": write_text(out / f"{self.spec.key}.md", self.to_markdown()),
            "tex": write_text(out / f"{self.spec.key}.tex", self.to_latex()),
            "csv": write_table(self.cells, out / f"{self.spec.key}.csv"),
        }


def row_label(agent: str, setting: str) -> str:
    """The agent's display name, with its setting in parentheses when it has one."""
    name = display_name(agent)
    return f"{name} ({setting})" if setting else name


def _range(values) -> str:
    values = sorted(set(int(v) for v in values))
    if not values:
        return "0"
    return str(values[0]) if values[0] == values[-1] else f"{values[0]}–{values[-1]}"


def paper_table(final: pd.DataFrame, key: str, k: int = 10, ddof: int = 1) -> PaperTable:
    """Lay out table ``key`` (``table1``, ``table3``, ``table4``, ``table5``) from final values.

    Args:
        final: the frame of :func:`final_metrics`.
        key: which table (see :data:`TABLES`).
        k: the ``k`` that ``final`` was computed with (for the caption).
        ddof: delta degrees of freedom of the std over seeds (1: sample std).

    Raises:
        ValueError: unknown ``key``.
    """
    if key not in TABLES:
        raise ValueError(f"table {key!r} is unknown; known tables: {', '.join(TABLES)}")
    spec = TABLES[key]
    scale = 100.0 if spec.metric == "success" else 1.0
    env_ids = {f"{fam}-{s}" for _, fam in spec.groups for s, _ in spec.scenarios}
    known = (*spec.agents, *(a for a in AGENT_INFO if a not in spec.agents))
    mine = final[final["env_id"].isin(env_ids) & final["agent"].str.lower().isin(known)]
    left_out = int((mine["overrides"] != "{}").sum())
    used = mine[mine["overrides"] == "{}"]

    agent_of = used["agent"].str.lower()
    # The paper's agents always have a row; any other agent (IC3Net, TarMAC; CommNet in Table 1) where it has runs.
    agents = [a for a in known if a in spec.agents or (agent_of == a).any()]
    # One row per setting an agent was run with (never averaged across); "" when it has no runs.
    table_rows = [(agent, setting) for agent in agents
                  for setting in (sorted(used.loc[agent_of == agent, "setting"].unique()) or [""])]

    rows = []
    for group, family in spec.groups:
        for scenario, _ in spec.scenarios:
            for agent, setting in table_rows:
                sel = used[(used["env_id"] == f"{family}-{scenario}") & (agent_of == agent) & (used["setting"] == setting)]
                vals = sel[spec.metric].to_numpy(dtype=float) * scale
                vals = vals[np.isfinite(vals)]
                mean = float(vals.mean()) if vals.size else np.nan
                std = float(vals.std(ddof=ddof)) if vals.size > ddof else np.nan
                rows.append(dict(agent=agent, setting=setting, group=group, scenario=scenario, source="ours",
                                 mean=mean, std=std, n_seeds=int(vals.size)))
                if group == spec.groups[0][0]:
                    pm, ps = spec.paper.get((agent, scenario), (np.nan, np.nan))
                    rows.append(dict(agent=agent, setting=setting, group=group, scenario=scenario, source="paper",
                                     mean=pm, std=ps, n_seeds=0))
    cells = pd.DataFrame(rows, columns=["agent", "setting", "group", "scenario", "source", "mean", "std", "n_seeds"])

    n_eval = int((used["basis"] == "eval").sum())
    n_prog = int((used["basis"] == "progress").sum())
    if n_eval and n_prog:
        how = (f"final = mean over evaluation episodes, sampled actions ({n_eval} run(s)) or of the last {k} "
               f"epochs ({n_prog} run(s) without evaluation)")
    elif n_eval:
        how = "final = mean over evaluation episodes on the training env, sampled actions"
    else:
        how = f"final = mean of the last {k} training epochs"
    if n_prog and "train" in used and (used.loc[used["basis"] == "progress", "train"].map(_curriculum_end) > 0).any():
        how += " (with an arrival curriculum, of those at the env's own rate)"
    ours = cells[(cells.source == "ours") & (cells.n_seeds > 0)]
    if len(ours):
        mine_text = (f"Ours: {how}; mean ± std (ddof {ddof}) over {_range(ours['n_seeds'])} seeds per cell, "
                     f"{_range(used['epochs'])} epochs per run.")
    else:
        mine_text = "Ours: no runs yet."
    caption = f"{mine_text} Paper: its Table {key[-1]}. {MISSING} = no runs / no number."
    later = [display_name(a) for a in agents if a not in spec.agents]
    if later:
        caption += f" {' and '.join(later)}: not in the paper's table."
    if any(setting for _, setting in table_rows):
        caption += " Runs of one agent with different trainer settings are separate rows."
    if left_out:
        caption += f" {left_out} run(s) with env overrides left out."
    return PaperTable(spec, cells, caption)


def paper_tables(final: pd.DataFrame, k: int = 10, ddof: int = 1) -> dict[str, PaperTable]:
    """Every table of :data:`TABLES`, keyed like it."""
    return {key: paper_table(final, key, k=k, ddof=ddof) for key in TABLES}
