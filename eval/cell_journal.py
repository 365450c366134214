"""The journal of a closed-loop evaluation: every finished cell (or sweep), one JSON line each, so a
killed ``birodiff eval`` or ``robustness`` continues with ``--resume`` where it stopped.

A line is ``{"key": KEY, "output": OUTPUT}``. KEY holds everything a cell's episodes depend on:
the protocol (episodes, duration, episode seed, perturbation, warm-up), the controller's spec and
what it was built from (the checkpoint's fingerprint, the sampling seed), and the task (a cell's
terrain and speed, or a sweep and speed). Evaluation is deterministic given these, so a kept cell
equals the one a fresh run would give. A line whose key differs (another checkpoint under the same
path, other episodes) is not used; a line cut short by a kill is ignored. The code's version is not
in the key: resume a run under the code that started it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from functools import partial
from pathlib import Path

from biro_model.atomic import json_text
from biro_model.provenance import file_fingerprint

JOURNAL_NAME = "cells.jsonl"


def controller_identity(name: str, make: Callable) -> dict:
    """What a controller factory builds from: ``parse_controller``'s factories are
    ``partial(build, path, options, seed)``, their file named by its fingerprint; another factory
    (an API user's own) is known by its name alone."""
    if not isinstance(make, partial):
        return {"spec": name}
    args = []
    for value in make.args:
        if isinstance(value, str | Path) and Path(value).is_file():
            value = {"file": file_fingerprint(value)}
        args.append(value)
    return {"spec": name, "args": args, "keywords": make.keywords}


def task_key(protocol: dict, identity: dict, task: tuple) -> str:
    """One canonical string per (protocol, controller, task): equal iff the cell's results are."""
    return json.dumps({"protocol": protocol, "controller": identity, "task": list(task)}, sort_keys=True, default=str)


class CellJournal:
    """Append-only: one flushed and synced line per finished task."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def load(self) -> dict[str, object]:
        """key -> output of every whole line. A last line torn by a kill is ignored, and ended, so
        the lines appended after it stay whole."""
        if not self.path.exists():
            return {}
        text = self.path.read_text()
        if text and not text.endswith("\n"):
            with self.path.open("a") as f:
                f.write("\n")
        kept: dict[str, object] = {}
        for line in text.splitlines():
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(entry, dict) and "key" in entry and "output" in entry:
                kept[entry["key"]] = entry["output"]
        return kept

    def append(self, key: str, output: object) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(json_text({"key": key, "output": output}, indent=None) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)
