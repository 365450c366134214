"""Training curves, one writer for every trainer: rows of numbers per epoch or iteration, as a CSV
and a PNG of named panels, both written atomically (a killed run keeps the previous pair), and on
request as TensorBoard scalars (``--tensorboard DIR``), one per numeric column of a row."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biro_model.atomic import atomic_path


@dataclass(frozen=True)
class Panel:
    """One plot: ``series`` are (row key, legend label) pairs drawn against the curve's x key."""

    title: str
    series: tuple[tuple[str, str], ...]
    ylabel: str = ""
    log_y: bool = False


def write_csv(path: Path, rows: Sequence[dict], fieldnames: Sequence[str]) -> None:
    """``rows`` as CSV with these columns (a row's missing key is an empty cell)."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fieldnames))
        writer.writeheader()
        writer.writerows(rows)


def pyplot():  # the matplotlib.pyplot module
    """matplotlib's pyplot on the file-only Agg backend. Imported on first use (it takes a second);
    a trainer calls this before its first epoch, so a Ctrl-C lands in the training and not inside
    the initialisation of one of matplotlib's extension modules, which turns it into an ImportError
    and a traceback."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot(path: Path, rows: Sequence[dict], x: str, panels: Sequence[Panel]) -> None:
    """The panels side by side, x = ``rows[i][x]``; a missing or empty value is a gap."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(1 + 4.7 * len(panels), 3.6), squeeze=False)
    xs = [float(r[x]) for r in rows]
    for ax, panel in zip(axes[0], panels, strict=True):
        for key, label in panel.series:
            ax.plot(xs, [_value(r.get(key)) for r in rows], label=label)
        ax.set_xlabel(x)
        ax.set_ylabel(panel.ylabel)
        ax.set_title(panel.title)
        if panel.log_y:
            ax.set_yscale("log")
        if len(panel.series) > 1:
            ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def _value(cell: object) -> float:
    """A curve cell as a number: None or "" (a CSV's empty cell) is a gap."""
    return np.nan if cell is None or cell == "" else float(cell)  # type: ignore[arg-type]


# Row keys whose first word is a group: loss_value -> loss/value in TensorBoard's panels.
GROUPS = ("loss", "reward", "metrics", "train", "val")


class TensorBoardLog:
    """TensorBoard scalars of curve rows: every numeric value of a row at step ``row[x]``, its tag
    the key with the group split off (``reward_tracking_lin_vel`` -> ``reward/tracking_lin_vel``).
    A resumed run appends to the same folder from the step it resumed at."""

    def __init__(self, folder: str | Path, x: str):
        from torch.utils.tensorboard import SummaryWriter

        self.writer, self.x = SummaryWriter(log_dir=str(folder)), x

    def add(self, row: dict) -> None:
        step = int(row[self.x])
        for key, value in row.items():
            if key == self.x or isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            group, _, rest = key.partition("_")
            self.writer.add_scalar(f"{group}/{rest}" if group in GROUPS and rest else key, float(value), step)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
