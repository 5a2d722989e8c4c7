"""Result files and plots of the experiments, all written atomically (temporary file + ``os.replace``)."""

from __future__ import annotations

import fcntl
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from sim.atomic import atomic_write_bytes


def atomic_write(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` via a temporary file in the same folder and ``os.replace``."""
    return atomic_write_bytes(path, data)


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON (numpy scalars converted)."""
    return atomic_write(path, (json.dumps(obj, indent=2, default=_json_default) + "\n").encode())


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def save_figure(fig: Any, path: str | os.PathLike[str]) -> Path:
    """Atomically save a matplotlib figure as PNG and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return atomic_write(path, buf.getvalue())


def plot_curve(path: str | os.PathLike[str], series: dict[str, tuple[list[float], list[float]]],
               xlabel: str, ylabel: str, title: str, window: int = 20) -> Path:
    """A PNG of one or more (x, y) series with a running mean over ``window`` points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, (x, y) in series.items():
        y = np.asarray(y, dtype=float)
        if len(y) == 0:
            continue
        w = max(1, min(window, len(y)))
        smooth = np.convolve(y, np.ones(w) / w, mode="valid")
        ax.plot(np.asarray(x)[w - 1:], smooth, label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if series:
        ax.legend()
    return save_figure(fig, path)


def append_jsonl(path: str | os.PathLike[str], row: dict[str, Any]) -> None:
    """Append ``row`` as one JSON line, flushed and fsynced (a crash loses at most that line).

    A last line torn by an interrupted append is closed first, so the new row stays readable.
    Appends hold the file's ``flock``, so processes appending to one file do not interleave.
    """
    line = json.dumps(row, default=_json_default) + "\n"  # serialised first: a bad row writes nothing
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as f:
        fcntl.flock(f, fcntl.LOCK_EX)  # drivers sharing a campaign folder append one at a time
        f.seek(0, os.SEEK_END)
        if f.tell() > 0:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                line = "\n" + line
        f.write(line.encode("utf-8"))
        f.flush()
        os.fsync(f.fileno())
