"""Evaluation: eval, report, robustness (closed loop) and fit-report (open loop, on a dataset's labels)."""

from __future__ import annotations

import argparse
import sys

from biro_model.atomic import json_text
from eval.cli.common import add_backend, backend_of, floats, fresh_output, specs


def _eval(args) -> int:
    from pathlib import Path

    from biro_model.perturbations import parse_perturbations
    from eval.controllers import parse_controller
    from eval.evaluate import TERRAIN_SETS, EvalConfig, evaluate, sweeps_for

    journal = _journal(args)
    controllers = dict(parse_controller(spec, args.seed) for spec in args.controller)
    terrains = TERRAIN_SETS.get(args.terrains) or specs(args.terrains)
    config = EvalConfig(
        terrains=terrains,
        speeds=floats(args.speeds),
        episodes=args.episodes,
        duration=args.duration,
        seed=args.seed,
        perturb=parse_perturbations(args.perturb),
    )
    out = Path(args.out)
    sweeps = sweeps_for(args.terrains, args.sweep)
    results = evaluate(
        controllers,
        config,
        progress=not args.json,
        sweeps=sweeps,
        video_dir=out / "videos" if args.video else None,
        video_format=args.video or "mp4",
        backend=backend_of(args),
        journal=journal,
    )
    results["command"] = "birodiff " + " ".join(sys.argv[1:])
    return _print_results(results, out, args.json)


def _journal(args):
    """The run's journal in OUT (every finished cell): continued with --resume, started afresh
    otherwise (an existing non-empty OUT needs --overwrite)."""
    from pathlib import Path

    from biro_model.errors import ConfigError
    from eval.cell_journal import JOURNAL_NAME, CellJournal

    if args.resume and args.overwrite:
        raise ConfigError(f"{args.command}: --resume continues OUT's run, --overwrite starts it again; give one")
    fresh_output(args.out, args.overwrite or args.resume, "--resume to continue its run, or --overwrite")
    journal = CellJournal(Path(args.out) / JOURNAL_NAME)
    if not args.resume:
        journal.clear()
    return journal


def _print_results(results: dict, out, as_json: bool) -> int:
    from eval.report import table_markdown, write_outputs

    paths = write_outputs(results, out)
    if as_json:
        print(json_text({"cells": results["cells"], "out": str(out)}, indent=2))
    else:
        print(table_markdown(results))
        print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _report(args) -> int:
    from pathlib import Path

    from eval.report import combine_results, pool_results, robustness_results

    robustness = robustness_results(args.results)
    if robustness is not None:
        return _pooled_robustness(args, robustness)
    results = (pool_results if args.pool else combine_results)(args.results)
    return _print_results(results, Path(args.out), args.json)


def _pooled_robustness(args, results: list[dict]) -> int:
    """report --pool over `birodiff robustness` results: their draws pooled, paired with the baseline."""
    from pathlib import Path

    from biro_model.atomic import write_json, write_text
    from biro_model.errors import ConfigError
    from eval.robustness import pool_robustness, table_markdown

    if not args.pool:
        raise ConfigError("report: robustness results add up as draws of other seeds; give --pool")
    pooled = pool_robustness(args.results, results)
    out = Path(args.out)
    write_json(out / "results.json", pooled)
    write_text(out / "table.md", table_markdown(pooled))
    print(json_text(pooled["summary"], indent=2) if args.json else table_markdown(pooled))
    return 0


def _robustness(args) -> int:
    from pathlib import Path

    from biro_model.atomic import write_json, write_text
    from eval.controllers import parse_controller
    from eval.robustness import PERTURBATIONS, RobustnessConfig, robustness, table_markdown

    journal = _journal(args)
    controllers = dict(parse_controller(spec, args.seed) for spec in args.controller)
    config = RobustnessConfig(
        terrains=specs(args.terrains),
        speeds=floats(args.speeds),
        episodes=args.episodes,
        duration=args.duration,
        seed=args.seed,
        perturbations=tuple(args.perturbations.split(",")) if args.perturbations else tuple(PERTURBATIONS),
    )
    result = robustness(controllers, config, progress=not args.json, backend=backend_of(args), journal=journal)
    out = Path(args.out)
    write_json(out / "results.json", result)
    write_text(out / "table.md", table_markdown(result))
    print(json_text(result, indent=2) if args.json else table_markdown(result))
    return 0


def _fit_report(args) -> int:
    from pathlib import Path

    from biro_model.atomic import write_json, write_text
    from eval.imitation import ImitationConfig, imitation_report, table_markdown

    config = ImitationConfig(
        episodes_per_cell=args.episodes, start_s=args.start_s, worst=args.worst, seed=args.seed
    )  # checked before any work
    if args.out:
        fresh_output(args.out, args.overwrite)
    report = imitation_report(args.controller, args.data, config)
    report["command"] = "birodiff " + " ".join(sys.argv[1:])
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "fit.json", report)
        write_text(out / "fit.md", table_markdown(report))
    print(json_text(report, indent=2) if args.json else table_markdown(report).rstrip("\n"))
    return 0


RESUME_HELP = "continue the run in --out: the cells it finished (OUT/cells.jsonl) are kept, the rest run"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="closed-loop evaluation of controllers on terrains and speeds")
    p.add_argument(
        "--controller",
        action="append",
        required=True,
        help="rl[:CKPT], diffusion[:CKPT][?sampler=ddim&steps=10], bc, mpc[:CONFIG.json], stand",
    )
    from eval.evaluate import PAPER_SWEEP, TERRAIN_SETS, EvalConfig

    ec = EvalConfig()
    p.add_argument(
        "--terrains",
        default="paper",
        help=f"terrain specs, or a named set: {', '.join(f'{k} ({chr(44).join(v)})' for k, v in TERRAIN_SETS.items())}"
        f"; paper adds --sweep {PAPER_SWEEP} unless one is given (default %(default)s)",
    )
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in ec.speeds), help="m/s (%(default)s)")
    p.add_argument("--episodes", type=int, default=ec.episodes, help="robots per cell (%(default)s)")
    p.add_argument("--duration", type=float, default=ec.duration, help="s per episode (%(default)s)")
    p.add_argument("--seed", type=int, default=ec.seed, help="episode seeds seed.. (%(default)s)")
    p.add_argument("--perturb", default="", help="e.g. friction=0.5:1.25,push=0.5,obs_noise=1,delay=1")
    p.add_argument("--sweep", action="append", help="find the hardest value survived, e.g. slope:deg=0..25:1")
    p.add_argument(
        "--video",
        nargs="?",
        const="mp4",
        choices=["mp4", "gif"],
        help="a video of episode 0 of every cell under OUT/videos (mp4, or gif)",
    )
    add_backend(p, 0, "cells in parallel processes (0: one per core)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty --out")
    p.add_argument("--resume", action="store_true", help=RESUME_HELP)
    p.add_argument("--out", required=True, help="results folder (results.json, table.md, plots)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_eval)

    p = sub.add_parser("report", help="one table and plot from several eval results.json of one protocol")
    p.add_argument(
        "results", nargs="+", help="results.json files written by birodiff eval (or, with --pool, robustness)"
    )
    p.add_argument(
        "--pool",
        action="store_true",
        help="the files are draws of other episode seeds (eval --seed 0, --seed 10, ...): each cell "
        "holds every draw's episodes, with the episodes walked per draw; robustness results pool the "
        "same way, each controller paired with the baseline over every draw",
    )
    p.add_argument("--out", required=True, help="report folder (table.md, plots)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_report)

    from eval.robustness import PERTURBATIONS, RobustnessConfig

    rc = RobustnessConfig()
    p = sub.add_parser("robustness", help="controllers under each env perturbation beside a baseline (the first)")
    p.add_argument("--controller", action="append", required=True, help="repeat; the first is the baseline")
    p.add_argument("--terrains", default=",".join(rc.terrains), help="%(default)s")
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in rc.speeds), help="%(default)s")
    p.add_argument("--episodes", type=int, default=rc.episodes, help="per cell (%(default)s)")
    p.add_argument("--duration", type=float, default=rc.duration, help="s per episode (%(default)s)")
    p.add_argument(
        "--perturbations",
        default="",
        help=f"names, comma-separated (default all: {', '.join(PERTURBATIONS)})".replace("%", "%%"),
    )
    p.add_argument("--seed", type=int, default=rc.seed)
    add_backend(p, 1, "cells in parallel processes")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty --out")
    p.add_argument("--resume", action="store_true", help=RESUME_HELP)
    p.add_argument("--out", required=True, help="results folder (results.json, table.md, plots)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_robustness)
    _register_fit_report(sub)


def _register_fit_report(sub: argparse._SubParsersAction) -> None:
    from eval.imitation import ImitationConfig

    ic = ImitationConfig()
    p = sub.add_parser(
        "fit-report",
        help="open-loop action error of a policy on a dataset's labels, per source, cell, joint and episode phase",
    )
    p.add_argument(
        "--controller",
        required=True,
        help="a controller that reads the observation alone: diffusion[:CKPT], bc, rl[:CKPT], onnx:FILE, stand",
    )
    p.add_argument("--data", required=True, help="the demo dataset (.h5) whose labels it is scored on")
    p.add_argument(
        "--episodes",
        type=int,
        default=ic.episodes_per_cell,
        help="episodes per (source, terrain, speed) cell, drawn with --seed (0: all)",
    )
    p.add_argument(
        "--start-s", type=float, default=ic.start_s, help="the start phase: the first seconds of an episode from rest"
    )
    p.add_argument("--worst", type=int, default=ic.worst, help="worst steps listed")
    p.add_argument("--seed", type=int, default=ic.seed)
    p.add_argument("--out", help="also write fit.json and fit.md into this folder")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty --out")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_fit_report)
