"""Progress rows as TensorBoard scalars (``--logger tensorboard``), beside progress.csv.

progress.csv stays the source of every table and figure; this only mirrors each
row, as it is written, into ``RUN_DIR/tensorboard/`` so that a user can watch
runs in TensorBoard. A resumed run appends its redone epochs again; TensorBoard
shows the latest value of a step.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

#: The run folder's subfolder with the event files.
TENSORBOARD_DIR = "tensorboard"
#: The ``--logger`` choices: the CSV alone, or also TensorBoard.
LOGGERS = ("csv", "tensorboard")


class TensorBoardLogger:
    """``logger(run_dir, epoch, row)`` adds a progress row's numbers as scalars ``train/<column>``.

    Raises:
        ValueError: the tensorboard package is not installed (the message says how).
    """

    def __init__(self) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ValueError("--logger tensorboard needs the tensorboard package: "
                             "pip install 'imanet-sumo[tensorboard]'") from None
        self._writer_class = SummaryWriter
        self._writers: dict[Path, Any] = {}

    def __call__(self, run_dir: str | Path, epoch: int, row: dict[str, Any]) -> None:
        run_dir = Path(run_dir)
        if run_dir not in self._writers:
            self._writers[run_dir] = self._writer_class(str(run_dir / TENSORBOARD_DIR))
        writer = self._writers[run_dir]
        for key, value in row.items():
            if key != "epoch" and isinstance(value, (int, float)) and not isinstance(value, bool):
                writer.add_scalar(f"train/{key}", value, epoch)
        writer.flush()  # a run stopped at any moment keeps every epoch it wrote

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()


EpochHook = Callable[[Path, int, dict], None]


@contextmanager
def epoch_hook(logger: str, on_epoch: EpochHook | None = None) -> Iterator[EpochHook | None]:
    """The trainer's hook after each saved epoch for ``logger`` (one of :data:`LOGGERS`):
    ``on_epoch`` itself for ``csv``; for ``tensorboard``, the row as scalars and then
    ``on_epoch``, with the event files closed on leaving. Scalars first: a hook that
    raises stops the run after an epoch that is saved, and a resume starts after it.

    Raises:
        ValueError: an unknown logger, or tensorboard without its package (before any work).
    """
    if logger not in LOGGERS:
        raise ValueError(f"logger={logger!r}: must be one of {', '.join(LOGGERS)}")
    if logger == "csv":
        yield on_epoch
        return
    board = TensorBoardLogger()

    def hook(run_dir: Path, epoch: int, row: dict) -> None:
        board(run_dir, epoch, row)
        if on_epoch is not None:
            on_epoch(run_dir, epoch, row)

    try:
        yield hook
    finally:
        board.close()
