"""Where each controller falls under every perturbation at once, by the robot the episode drew,
and which pushes its falls followed.

Reads robustness run folders (``results.json`` with each episode's ``robot``: ground friction,
base mass offset, control steps of action delay; and ``push_before_fall``) and pools them (an
episode found twice counts once). Per speed and per drawn term (delay 0 / 1 / 2 steps; friction and
mass offset in three equal bins of their ranges), each controller's episodes survived and, beside
the baseline (the first controller of the first folder), the pairs it fell in alone and walked in
alone. Then per speed and controller its falls: how long after the last push, and that push's
direction (forward, backward: along the walking direction +x, lateral) and size.

    python docs/results/paired_robustness/robots.py OUT.json RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from eval.robustness import KICK_DIRECTIONS, kick_direction

# The robustness row ``all``: friction U[0.4, 1.5], base mass offset U[-0.123, 0.123] kg.
BINS = {"friction": (0.4, 1.5), "mass_offset_kg": (-0.123, 0.123)}


def bin_of(term: str, robot: dict) -> str:
    if term == "delay_steps":
        return str(robot[term])
    lo, hi = BINS[term]
    k = min(2, int(3 * (robot[term] - lo) / (hi - lo)))
    edges = [lo + (hi - lo) * i / 3 for i in range(4)]
    return f"{edges[k]:.2f}..{edges[k + 1]:.2f}"


def main(out: str, folders: list[str]) -> dict:
    unique, baseline = {}, None
    for folder in folders:
        result = json.loads((Path(folder) / "results.json").read_text())
        baseline = baseline or result["summary"][0]["controller"]
        for e in result["episodes"]:
            if e["perturbation"] == "all":
                unique.setdefault((e["controller"], e["terrain"], e["speed"], e["seed"]), e)
    controllers = list(dict.fromkeys(key[0] for key in unique))
    table: dict = {"baseline": baseline, "rows": []}
    for speed in sorted({key[2] for key in unique}):
        for term in ("delay_steps", "friction", "mass_offset_kg"):
            groups: dict[str, dict] = {}
            for (controller, terrain, v, seed), e in unique.items():
                if v != speed:
                    continue
                group = groups.setdefault(bin_of(term, e["robot"]), {c: {} for c in controllers})
                group[controller][(terrain, seed)] = e["survived"]
            for value in sorted(groups, key=lambda s: float(s.split("..")[0])):
                group = groups[value]
                row = {"speed": speed, "term": term, "bin": value, "episodes": len(group[baseline])}
                for c in controllers:
                    mine, ref = group[c], group[baseline]
                    row[c] = {"survived": sum(mine.values())}
                    if c != baseline:
                        row[c]["fell_alone"] = sum(ref[k] and not mine[k] for k in mine)
                        row[c]["walked_alone"] = sum(mine[k] and not ref[k] for k in mine)
                table["rows"].append(row)
    table["falls"] = falls(unique, controllers, baseline)
    Path(out).write_text(json.dumps(table, indent=1) + "\n")
    return table


def falls(unique: dict, controllers: list[str], baseline: str) -> list[dict]:
    """Per speed and controller: its falls (and those it fell in alone) by the push before them."""
    rows = []
    for speed in sorted({key[2] for key in unique}):
        for c in controllers:
            mine = {key[1:]: e for key, e in unique.items() if key[0] == c and key[2] == speed and not e["survived"]}
            alone = {k for k in mine if unique[(baseline, *k)]["survived"]} if c != baseline else set()
            for name, keys in (("falls", set(mine)), ("fell_alone", alone)):
                pushes = [mine[k]["push_before_fall"] for k in keys]
                after = [p for p in pushes if p is not None]
                directions = [kick_direction(p["kick_mps"]) for p in after]
                rows.append(
                    {
                        "speed": speed,
                        "controller": c,
                        "which": name,
                        "episodes": len(keys),
                        "after_a_push_within_1.5_s": sum(p["s_before_fall"] <= 1.5 for p in after),
                        "no_push_before": len(pushes) - len(after),
                        "s_before_fall_median": sorted(p["s_before_fall"] for p in after)[len(after) // 2]
                        if after
                        else None,
                        "direction": {d: directions.count(d) for d in KICK_DIRECTIONS},
                        "kick_mps_mean": round(sum(math.hypot(*p["kick_mps"]) for p in after) / len(after), 3)
                        if after
                        else None,
                    }
                )
    return rows


def markdown(table: dict) -> str:
    rows = table["rows"]
    controllers = [k for k in rows[0] if k not in ("speed", "term", "bin", "episodes")]
    head = "| m/s | drawn | episodes | " + " | ".join(controllers) + " |"
    lines = [head, "|---" * (3 + len(controllers)) + "|"]
    for r in rows:
        cells = []
        for c in controllers:
            entry = r[c]
            alone = f" ({entry['fell_alone']} / {entry['walked_alone']})" if "fell_alone" in entry else ""
            cells.append(f"{entry['survived']}{alone}")
        lines.append(f"| {r['speed']:g} | {r['term']} {r['bin']} | {r['episodes']} | " + " | ".join(cells) + " |")
    head = "| m/s | controller | falls | within 1.5 s of a push | median s after it | forward / backward / lateral"
    lines += ["", head + " | mean kick m/s |"]
    lines.append("|---" * 7 + "|")
    for r in table["falls"]:
        d = " / ".join(str(r["direction"][k]) for k in KICK_DIRECTIONS)
        name = r["controller"] + (" (fell alone)" if r["which"] == "fell_alone" else "")
        lines.append(
            f"| {r['speed']:g} | {name} | {r['episodes']} | {r['after_a_push_within_1.5_s']} | "
            f"{r['s_before_fall_median']} | {d} | {r['kick_mps_mean']} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown(main(sys.argv[1], sys.argv[2:])))
