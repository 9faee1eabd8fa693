"""Analysis of run folders: a pure function of files (no torch, no SUMO simulation).

- :mod:`analysis.runs`: :func:`load_runs` (config + progress.csv, one row per run and
  epoch) and :func:`load_episodes` (evaluation episodes).
- :mod:`analysis.tables`: the paper's Tables 1, 3, 4, 5 beside our numbers.
- :mod:`analysis.curves`: learning curves (mean ± std over seeds) and the numbers behind them.
- :mod:`analysis.paired`: paired differences by seed between agents (A - B, seed for seed).
- :mod:`analysis.collisions`: SUMO collision events, aggregates, network heatmap.
- :mod:`analysis.attention`: IMANet attention weight against distance / junctions.
- :mod:`analysis.report`: :func:`build_report`, all of it into a folder with index.md.
"""

from analysis.report import build_report
from analysis.runs import BrokenRunWarning, load_episodes, load_runs

__all__ = ["BrokenRunWarning", "build_report", "load_episodes", "load_runs"]
