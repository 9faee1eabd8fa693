"""Run folder I/O: config.json, progress.csv, checkpoints (layout in docs/CONTRACTS.md).

Every write that analysis may read while a run is going on is atomic: the data
goes to a temporary file in the same folder, then ``os.replace`` puts it in
place, so a reader (or a run killed mid-write) never sees half a file.
``progress.csv`` grows by appended rows; a row appended after the last
checkpoint is dropped on resume (:func:`truncate_progress`).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

from collections.abc import Callable

# Files are created with the mode a plain open() gives them (0666 less the umask): the
# temp files of atomic writes are private (0600) until renamed, and a run folder
# held 0600 files beside an appended 0644 progress.csv.
_UMASK = os.umask(0)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Call ``write(tmp_path)`` on a temp file beside ``path``, then rename it to ``path``.

    The one atomic write of the project (run folders, reports, analysis tables): a
    reader sees the old file or the new one, never a part. The file gets
    :data:`FILE_MODE`, like any file this tool writes.

    Args:
        path: the final file; its folder is created if missing.
        write: writes the whole file to the path it is given.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, FILE_MODE)
        with open(tmp, "rb") as f:  # on disk before the rename, so a crash leaves the old file or the new one
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path

CONFIG_FILE = "config.json"
PROGRESS_FILE = "progress.csv"
EVAL_DIR = "eval"  # eval/<env id>[@<network>]/ per evaluation of the best checkpoint
#: The folder of each checkpoint's evaluations: the last checkpoint's sit beside the best's,
#: so that a policy that collapsed after its best epoch shows beside the best it once had.
EVAL_DIRS = {"best": EVAL_DIR, "last": "eval-last"}
EPISODES_FILE = "episodes.csv"
#: The same episodes replayed with greedy actions (beside sampled ones, the default).
GREEDY_EPISODES_FILE = "episodes_greedy.csv"
#: The tag of an evaluation folder of greedy actions only (``eval/<env_id>+greedy/``): its
#: episodes.csv holds greedy episodes, which must not pass for the sampled ones of ``eval/<env_id>/``.
GREEDY_TAG = "+greedy"
SUMMARY_FILE = "summary.json"  # an evaluation's last file: with it the evaluation is whole
ATTENTION_FILE = "attention.npz"  # the attention weights of an evaluation (IMANet, TarMAC)
FAILED_FILE = "failed.json"  # left by imanet_sumo.sweep when a run's process failed
CHECKPOINT_DIR = "checkpoints"
CHECKPOINTS = ("last", "best")
PROGRESS_COLUMNS = (
    "epoch", "env_steps", "episodes", "success", "steps", "reward", "collisions",
    "entropy", "policy_loss", "value_loss", "wall_time",
)
CONFIG_KEYS = ("env_id", "agent", "seed", "overrides", "train", "model", "obs_dim", "n_agents", "n_actions")
#: config.json's "train" keys that a run leaves out where they are off (the arrival curriculum,
#: added after the first runs), with the values their absence means: so a run without a
#: curriculum has the config of one trained before the option existed.
TRAIN_OPTIONAL = {"curriculum_p_arrive": 0.0, "curriculum_start": 0, "curriculum_end": 0}


def eval_dir_name(checkpoint: str) -> str:
    """``eval`` (the best checkpoint's evaluations) or ``eval-last`` (the last's)."""
    if checkpoint not in EVAL_DIRS:
        raise ValueError(f"checkpoint={checkpoint!r}: must be one of {', '.join(EVAL_DIRS)}")
    return EVAL_DIRS[checkpoint]


def evaluation_dir(run_dir: str | os.PathLike, folder: str, checkpoint: str = "best") -> Path:
    """``RUN_DIR/eval/<folder>`` (best checkpoint) or ``RUN_DIR/eval-last/<folder>`` (last)."""
    return Path(run_dir) / eval_dir_name(checkpoint) / folder


def network_name(net_file: str | os.PathLike) -> str:
    """A user's network by its file name (``/x/star5.net.xml`` -> ``star5``): eval folders
    (``eval/sumo-intersection@star5``), sweep folder tags and analysis tables name it so."""
    return Path(net_file).name.split(".")[0]


def read_summary(folder: str | os.PathLike) -> dict[str, Any]:
    """The ``summary.json`` of an evaluation folder; empty where there is none or it cannot be read."""
    try:
        summary = json.loads((Path(folder) / SUMMARY_FILE).read_text())
    except (OSError, ValueError):
        return {}
    return summary if isinstance(summary, dict) else {}


def evaluated_net_file(folder: Path) -> str | None:
    """The user's network an evaluation folder ran on (its ``summary.json``'s ``net_file``;
    a transfer's differs from the run's), None where the summary names none."""
    overrides = read_summary(folder).get("overrides")
    net = overrides.get("net_file") if isinstance(overrides, dict) else None
    return net if isinstance(net, str) and net else None


def agent_seed_folder(agent: str, seed: int) -> str:
    """``<agent>/seed-<seed>``: where a run sits under its env's folder, for ``train``
    (``runs/<env_id>/``, or ``--out``) and sweeps (``OUT/<env>[+tag]/``) alike."""
    return f"{agent}/seed-{seed}"


def override_tag(overrides: dict[str, Any], canonical: bool = False) -> str:
    """A short, filesystem-safe tag of an override set, e.g. ``+p_arrive=0.3+n_max=5``.

    Values that don't survive sanitising, and long tags, get a hash of the exact
    settings so two different sets never share a folder. ``canonical`` (evaluation
    folders) also writes a whole float as an int (1.0 and 1 are one value) and hashes a
    string holding the tag's own separators ({"a": "x+b=y"} is not {"a": "x", "b": "y"});
    sweep run folders keep the plain form, so an existing sweep finds its runs again.
    """
    if not overrides:
        return ""
    if canonical:
        overrides = {k: int(v) if isinstance(v, float) and v.is_integer() else v for k, v in overrides.items()}

    def shown(key: str, value: Any) -> str:
        if not isinstance(value, str):
            return json.dumps(value)
        if key.endswith("_file"):  # a network by its file name; the hash below tells paths apart
            return network_name(value)
        return value

    raw = "".join(f"+{k}={shown(k, v)}" for k, v in sorted(overrides.items()))
    safe = re.sub(r"[^A-Za-z0-9._=+-]", "-", raw)
    # A file is always hashed: two files of one name in different folders.
    separators = canonical and any(isinstance(v, str) and ("+" in v or "=" in v) for v in overrides.values())
    if safe != raw or len(safe) > 48 or separators or any(k.endswith("_file") for k in overrides):
        digest = hashlib.sha1(json.dumps(overrides, sort_keys=True).encode()).hexdigest()[:8]
        safe = safe[:40] + "+" + digest
    return safe


def remove_partial_writes(run_dir: str | os.PathLike) -> list[Path]:
    """Delete the temp files of atomic writes that a kill cut short (``.<name>.<random>.tmp``
    in the run folder and its checkpoints); they are never part of a run. Returns them."""
    gone = []
    for folder in (Path(run_dir), Path(run_dir) / "checkpoints"):
        for tmp in folder.glob(".*.tmp"):
            if tmp.is_file():
                tmp.unlink()
                gone.append(tmp)
    return gone


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temp file and ``os.replace`` (never half-written)."""
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically (strict JSON: a NaN or
    infinity is an error, never the non-standard ``NaN`` that other readers reject)."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


@contextlib.contextmanager
def replaced_folder(path: str | os.PathLike):
    """Fill a fresh folder beside ``path`` and put it in ``path``'s place at the end.

    Yields the fresh folder. On a normal exit the old ``path`` (if any) is renamed
    away, the fresh folder renamed to ``path``, and the old one deleted, so a
    reader sees the old folder whole, then (for an instant) none, then the new
    one whole, never a mix. On an exception or an
    interruption the fresh folder is deleted and ``path`` stays as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _clear_dead_replacements(path)
    fresh = Path(tempfile.mkdtemp(prefix=f".{path.name}.new-{os.getpid()}-", dir=path.parent))
    os.chmod(fresh, 0o777 & ~_UMASK)  # a folder's usual mode, not mkdtemp's private 0700
    try:
        yield fresh
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-{os.getpid()}-", dir=path.parent))
            os.replace(path, old / path.name)
            os.replace(fresh, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(fresh, path)
    finally:
        if fresh.exists():
            shutil.rmtree(fresh, ignore_errors=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def _clear_dead_replacements(path: Path) -> None:
    """Tidy what a killed :func:`replaced_folder` left beside ``path``: a fresh folder
    never swapped in is deleted; an old folder renamed away just before the kill, with
    nothing in ``path``'s place yet, is put back. Only folders of processes that are gone
    (their pid is in the name) are touched, so a concurrent writer keeps its own."""
    for kind in ("old", "new"):
        for leftover in sorted(path.parent.glob(f".{path.name}.{kind}-*")):
            pid = leftover.name[len(f".{path.name}.{kind}-"):].split("-", 1)[0]
            if not pid.isdigit() or _pid_alive(int(pid)):
                continue
            if kind == "old" and not path.exists() and (leftover / path.name).is_dir():
                os.replace(leftover / path.name, path)
            shutil.rmtree(leftover, ignore_errors=True)


def atomic_write_csv(path: str | os.PathLike, rows: list[dict[str, Any]], columns: list[str] | tuple[str, ...]) -> None:
    """Write ``rows`` as CSV with header ``columns`` atomically (missing cells empty)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="raise")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})
    atomic_write_text(path, buf.getvalue())


def _cell(value: Any) -> Any:
    # repr keeps every bit of a float, so two identical runs give identical files.
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return value


def check_new_run_dir(run_dir: str | os.PathLike) -> Path:
    """FileExistsError if ``run_dir`` exists and is not an empty folder (a run is never overwritten)."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise FileExistsError(f"run folder {str(run_dir)!r} is a file, not a folder: choose another --out")
    if run_dir.exists() and any(run_dir.iterdir()):
        raise FileExistsError(
            f"run folder {str(run_dir)!r} already exists and is not empty: pass --resume {run_dir} "
            "to continue it, or choose another --out"
        )
    return run_dir


def create_run_dir(run_dir: str | os.PathLike) -> Path:
    """Create an empty run folder; FileExistsError if one is already there (never overwrite)."""
    run_dir = check_new_run_dir(run_dir)
    (run_dir / CHECKPOINT_DIR).mkdir(parents=True, exist_ok=True)
    return run_dir


def write_config(run_dir: str | os.PathLike, config: dict[str, Any]) -> None:
    """Write ``config.json``; it must hold every key of :data:`CONFIG_KEYS`."""
    missing = [k for k in CONFIG_KEYS if k not in config]
    if missing:
        raise ValueError(f"run config lacks {', '.join(missing)}")
    atomic_write_json(Path(run_dir) / CONFIG_FILE, config)


def load_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """Read ``config.json`` of a run; FileNotFoundError if ``run_dir`` is not a run folder."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.parent.exists():
        raise FileNotFoundError(f"{str(run_dir)!r} does not exist (a run folder written by imanet-sumo train)")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{str(run_dir)!r} is a file, not a run folder (one written by imanet-sumo train)")
    if not path.is_file():
        raise FileNotFoundError(f"{str(run_dir)!r} is not a run folder: it has no {CONFIG_FILE}")
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None
    missing = [k for k in CONFIG_KEYS if k not in config] if isinstance(config, dict) else list(CONFIG_KEYS)
    if missing:
        raise ValueError(f"{path} is not a run config: it lacks {', '.join(missing)}")
    return config


def append_progress(run_dir: str | os.PathLike, row: dict[str, Any]) -> None:
    """Append one epoch row to ``progress.csv`` (header written with the first row)."""
    unknown = sorted(set(row) - set(PROGRESS_COLUMNS))
    if unknown:
        raise ValueError(f"progress row has unknown column(s) {', '.join(unknown)}")
    path = Path(run_dir) / PROGRESS_FILE
    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", encoding="utf-8", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(PROGRESS_COLUMNS), lineterminator="\n")
        if new:
            writer.writeheader()
        writer.writerow({k: _cell(row.get(k)) for k in PROGRESS_COLUMNS})
        fh.flush()
        os.fsync(fh.fileno())


def read_progress(run_dir: str | os.PathLike) -> list[dict[str, str]]:
    """The rows of ``progress.csv`` as dicts of strings ([] if there is none yet)."""
    path = Path(run_dir) / PROGRESS_FILE
    if not path.exists():
        return []
    with open(path, encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def truncate_progress(run_dir: str | os.PathLike, epochs: int) -> list[dict[str, str]]:
    """Keep the rows of the first ``epochs`` epochs (those a checkpoint covers); return them."""
    rows = [r for r in read_progress(run_dir) if int(r["epoch"]) <= epochs]
    atomic_write_csv(Path(run_dir) / PROGRESS_FILE, rows, PROGRESS_COLUMNS)
    return rows


def checkpoint_path(run_dir: str | os.PathLike, which: str = "last") -> Path:
    """Path of checkpoint ``which`` (``last`` or ``best``)."""
    if which not in CHECKPOINTS:
        raise ValueError(f"checkpoint={which!r}: must be one of {', '.join(CHECKPOINTS)}")
    return Path(run_dir) / CHECKPOINT_DIR / f"{which}.pt"


def save_checkpoint(run_dir: str | os.PathLike, which: str, payload: dict[str, Any]) -> None:
    """``torch.save`` ``payload`` to checkpoint ``which`` atomically."""
    import torch

    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(checkpoint_path(run_dir, which), buf.getvalue())


def _why_missing(run_dir: str | os.PathLike, which: str) -> str:
    """Why a run has no checkpoint ``which``: no epoch done yet, or (with an arrival
    curriculum) none yet at the env's own arrival probability, which the best needs."""
    if which == "best" and checkpoint_path(run_dir, "last").is_file():
        try:
            end = int(load_config(run_dir)["train"].get("curriculum_end", 0))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            end = 0
        if end:
            return (f"with its arrival curriculum the best checkpoint is kept only from epoch {end} on, "
                    "which the run has not reached; use --checkpoint last")
    return "the run has not finished an epoch yet"


def load_checkpoint(run_dir: str | os.PathLike, which: str = "last") -> dict[str, Any]:
    """Load checkpoint ``which``: tensors and plain data only, never code.

    ``weights_only=True`` refuses any pickled object but tensors, containers and
    numbers, so a checkpoint from a shared run folder cannot execute code.

    Raises:
        FileNotFoundError: the checkpoint is missing (the path is named).
        ValueError: it is empty, truncated, corrupt or holds anything but weights.
    """
    import pickle
    import zipfile

    import torch

    path = checkpoint_path(run_dir, which)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint {str(path)!r}: {_why_missing(run_dir, which)}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, AttributeError,
            KeyError, TypeError, IndexError) as err:
        if isinstance(err, pickle.UnpicklingError) and "Weights only load failed" in str(err):
            why = "it holds Python objects besides tensors and plain data, refused since loading them can run code"
        else:
            why = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(f"checkpoint {str(path)!r} cannot be loaded (empty, truncated, corrupt, or not "
                         f"plain weights): {why}") from None
    if not isinstance(payload, dict) or "epoch" not in payload:
        raise ValueError(f"checkpoint {str(path)!r} is not a checkpoint of this tool (no epoch)")
    return payload


def checkpoint_epoch(run_dir: str | os.PathLike, which: str = "last") -> int:
    """The epoch that ``checkpoints/WHICH.pt`` holds (0 if there is none, or it cannot be read)."""
    if not checkpoint_path(run_dir, which).is_file():
        return 0
    try:
        return int(load_checkpoint(run_dir, which)["epoch"])
    except (ValueError, KeyError, TypeError):  # KeyError, TypeError: a checkpoint without an int epoch
        # corrupt or truncated: the run is not finished; a sweep's resume fails with the
        # loader's message and leaves failed.json (a dry run just plans "resume")
        return 0
