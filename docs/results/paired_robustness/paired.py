"""Robustness draws pooled, each controller paired with the baseline episode by episode.

Reads each run folder's ``results.json`` (its ``episodes``) or, for runs recorded before
``birodiff robustness`` kept its episodes there, its cell journal ``cells.jsonl``; the episodes of
every folder are pooled (draws of other seeds add up; an episode found twice counts once) and
compared with ``eval.robustness.paired``.

    python docs/results/paired_robustness/paired.py BASELINE RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from eval.robustness import paired


def episodes_of(folder: Path) -> list[dict]:
    results = json.loads((folder / "results.json").read_text())
    if "episodes" in results:
        return results["episodes"]
    out = []
    for line in (folder / "cells.jsonl").read_text().splitlines():
        cell = json.loads(line)
        perturbation = next(
            r["perturbation"] for r in results["rows"] if r["controller"] == cell["output"][0]["controller"]
        )
        out += [{"perturbation": perturbation, **e} for e in cell["output"]]
    return out


def main(baseline: str, folders: list[str]) -> dict:
    # An episode run again (the same controller, cell and seed in two folders) counts once: seeded
    # runs reproduce exactly, so a baseline repeated beside each draw is not counted twice.
    unique = {}
    for folder in folders:
        for e in episodes_of(Path(folder)):
            unique.setdefault((e["perturbation"], e["controller"], e["terrain"], e["speed"], e["seed"]), e)
    episodes = list(unique.values())
    table = {}
    for perturbation in dict.fromkeys(e["perturbation"] for e in episodes):
        for controller in dict.fromkeys(e["controller"] for e in episodes):
            mine = [e for e in episodes if e["perturbation"] == perturbation and e["controller"] == controller]
            row = {"survived": sum(e["survived"] for e in mine), "episodes": len(mine)}
            row["at_0.3"] = sum(e["survived"] for e in mine if e["speed"] == 0.3)
            if controller != baseline:
                row.update(paired(episodes, perturbation, controller, baseline))
            table[f"{perturbation}: {controller}"] = row
    return table


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], sys.argv[2:]), indent=1))
