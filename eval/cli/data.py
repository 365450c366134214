"""Demo data: merge, data-info, rl-demos, mpc-demos."""

from __future__ import annotations

import argparse
import sys

from biro_model.atomic import json_text
from biro_model.data.io import DatasetError
from biro_model.errors import ConfigError
from eval.cli.common import add_backend, backend_of, floats, specs


def _merge(args) -> int:
    from biro_model.data.merge import format_summary, merge_datasets

    report = merge_datasets(
        args.inputs, args.output, balance=args.balance, overwrite=args.overwrite, strict=args.strict
    )
    for warning in report.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if args.json:
        print(
            json_text(
                {
                    "output": report.output,
                    "episodes": report.episodes,
                    "steps": report.steps,
                    "dropped": [vars(d) for d in report.dropped],
                    "timings_s": report.timings,
                    **report.summary,
                },
                indent=2,
            )
        )
    else:
        for d in report.dropped:
            print(f"dropped {d.file} episode {d.episode}: {d.reason}")
        print(format_summary(report.summary))
        print(
            f"\nwrote {report.output}: {report.episodes} episodes, {report.steps} steps, "
            f"{len(report.dropped)} episodes dropped"
        )
    return 0


def _data_info(args) -> int:
    from biro_model.data.io import DatasetReader
    from biro_model.data.merge import format_summary, summarise
    from biro_model.data.validate import validate

    with DatasetReader(args.file, allow_incomplete=args.allow_incomplete) as reader:
        problems = validate(reader)
        good = [ep for ep in reader.episodes() if ep.index not in problems]
        if not good:
            raise DatasetError(f"{args.file}: no valid episode")
        summary = summarise(reader, good)
        summary["bad_episodes"] = {str(k): v for k, v in sorted(problems.items())}
        summary["complete"] = reader.metadata["complete"]
        summary["source"] = reader.metadata["source"]
    if args.json:
        print(json_text(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0


def _record_config(args):
    from biro_model.data.recorder import RecordConfig

    return RecordConfig(
        speeds=floats(args.speeds),
        terrains=specs(args.terrains),
        steps_per_cell=args.steps,
        seed=args.seed,
        action_noise=args.action_noise,
        control_hz=args.control_hz,
        num_envs=args.envs,
        episode_s=args.episode_s,
        noise_backoff_fall_rate=args.noise_backoff,
    )


def _demo_walk(args):
    """The env of a demo recording: default, with ``--perturb`` applied (pushes, friction, ...)."""
    from biro_model.perturbations import parse_perturbations
    from biro_model.walk_batch import WalkConfig

    return WalkConfig(perturb=parse_perturbations(args.perturb))


def _rl_demos(args) -> int:
    from dataclasses import replace
    from functools import partial

    from biro_model.data.recorder import record_demos
    from biro_model.provenance import code_revision
    from biro_model.shipped import portable_path
    from eval.controllers import by_value
    from rl_teacher.policy import DEFAULT_CHECKPOINT, RLController

    checkpoint = args.checkpoint or str(DEFAULT_CHECKPOINT)
    RLController(checkpoint)  # fail early on a bad checkpoint
    if args.control_hz != 50.0:
        print(f"note: the RL teacher was trained at 50 Hz; recording at {args.control_hz} Hz as asked")
    backend = _recording_backend(args, "spawn")
    record, mixing = _record_config(args), None
    source = {"kind": "rl", "checkpoint": portable_path(checkpoint), "code": code_revision()}
    if args.actor is not None:
        from eval.relabel import relabelling

        # Another controller walks, the teacher labels: a DAgger round's data, episodes to the fall.
        share = 0.0 if args.teacher_share is None else args.teacher_share
        mixing, source = relabelling(checkpoint, args.actor, share, args.seed, carry_files=backend.ray)
        record = replace(record, keep_fallen=True)
    elif args.teacher_share is not None:
        raise ConfigError("rl-demos: --teacher-share applies only with --actor")
    make = partial(rl_teacher_for, checkpoint)
    report = record_demos(
        by_value(make) if backend.ray else make,
        record,
        args.out,
        source,
        overwrite=args.overwrite,
        progress=not args.json,
        walk=_demo_walk(args),
        resume=args.resume,
        workers=args.workers,
        backend=backend,
        mixing=mixing,
    )
    _print_record_report(report, args.json)
    return 0


def rl_teacher_for(checkpoint: str, num: int, rate):
    """A picklable factory of the RL teacher for demo recording (one checkpoint, any robot count)."""
    from rl_teacher.policy import RLController

    return RLController(checkpoint)


def _print_record_report(report: dict, as_json: bool) -> None:
    if as_json:
        print(json_text(report, indent=2))
        return
    print(f"wrote {report['path']}: {report['steps']} steps")
    for cell in report["short_cells"]:
        print(f"warning: cell {cell}: the controller fell too often to fill it", file=sys.stderr)


def _mpc_demos(args) -> int:
    from dataclasses import replace
    from functools import partial

    from biro_model.data.recorder import record_demos
    from mpc_teacher.config import MPCConfig, load_config
    from mpc_teacher.controller import demo_source, make_mpc

    config = load_config(args.config) if args.config else MPCConfig()
    first_swing = args.first_swing
    if args.first_swing_of:
        from biro_model.data.merge import first_swing_of

        if first_swing:
            raise ConfigError("mpc-demos: give --first-swing or --first-swing-of, not both")
        first_swing = first_swing_of(args.first_swing_of)
        if first_swing is None:
            raise ConfigError(f"--first-swing-of {args.first_swing_of}: no episode lifts one foot first from rest")
    if first_swing:
        config = replace(config, first_swing=first_swing)
    report = record_demos(
        partial(make_mpc, config=config),
        _record_config(args),
        args.out,
        demo_source(config),
        overwrite=args.overwrite,
        progress=not args.json,
        walk=_demo_walk(args),
        resume=args.resume,
        workers=args.workers,
        backend=_recording_backend(args),
    )
    _print_record_report(report, args.json)
    return 0


def _recording_backend(args, start_method: str = "fork"):
    """Local processes fork for the MPC teacher (its state is cheap to inherit) and spawn for the RL
    teacher (torch's threads do not survive a fork); Ray as asked."""
    from dataclasses import replace

    backend = backend_of(args)
    return backend if backend.ray else replace(backend, start_method=start_method)


def demo_args(p: argparse.ArgumentParser) -> None:
    """The options rl-demos and mpc-demos share; their defaults are RecordConfig's."""
    from biro_model.data.recorder import RecordConfig

    rc = RecordConfig()
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in rc.speeds), help="m/s (%(default)s)")
    p.add_argument("--terrains", default=",".join(rc.terrains), help="%(default)s")
    p.add_argument("--steps", type=int, default=rc.steps_per_cell, help="steps per (speed, terrain) cell (%(default)s)")
    p.add_argument("--seed", type=int, default=rc.seed)
    p.add_argument(
        "--action-noise", type=float, default=rc.action_noise, help="DART noise std on executed actions (rad)"
    )
    p.add_argument(
        "--noise-backoff",
        type=float,
        default=rc.noise_backoff_fall_rate,
        metavar="RATE",
        help="halve a cell's DART noise after a round of episodes in which more than RATE of the robots fell",
    )
    p.add_argument("--control-hz", type=float, default=rc.control_hz, help="%(default)s")
    p.add_argument("--envs", type=int, default=rc.num_envs, help="robots in parallel per cell (%(default)s)")
    p.add_argument("--episode-s", type=float, default=rc.episode_s, help="s per episode (%(default)s)")
    p.add_argument("--perturb", default="", help="env perturbations while recording, e.g. push=0.3,push_every=2")
    p.add_argument("--out", required=True, help="the dataset file to write (.h5)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--resume", action="store_true", help="continue an interrupted recording of --out (same options)")
    p.add_argument("--json", action="store_true")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("merge", help="merge demo datasets with alignment checks")
    p.add_argument("inputs", nargs="+", help="input datasets (.h5)")
    p.add_argument("-o", "--output", required=True, help="the merged dataset file to write (.h5)")
    p.add_argument("--balance", choices=["none", "source", "cell"], default="none", help="%(default)s")
    p.add_argument("--strict", action="store_true", help="refuse an input with a bad episode instead of dropping it")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_merge)

    p = sub.add_parser("data-info", help="summary of one demo dataset")
    p.add_argument("file", help="a dataset file (.h5)")
    p.add_argument("--allow-incomplete", action="store_true", help="read a killed job's .partial file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_data_info)

    p = sub.add_parser("rl-demos", help="record demonstrations of the RL teacher")
    p.add_argument("--checkpoint", help="RL teacher checkpoint (default: the shipped one)")
    p.add_argument(
        "--actor",
        metavar="CONTROLLER",
        help="another controller walks and the teacher labels every state it visits (a DAgger round's "
        "data; episodes kept up to a fall); `fit-report` on the file shows where that controller leaves "
        "its teacher on its own episodes",
    )
    p.add_argument(
        "--teacher-share",
        type=float,
        metavar="BETA",
        help="with --actor: the teacher executes its own action at each step with probability BETA (default: 0)",
    )
    add_backend(p, 1, "cells recorded in parallel processes (each steps its robots as one batch)")
    demo_args(p)
    p.set_defaults(run=_rl_demos)

    p = sub.add_parser("mpc-demos", help="record demonstrations of the optimal-control teacher")
    add_backend(p, 2, "cells recorded in parallel processes")
    p.add_argument("--config", help="MPCConfig JSON (e.g. mpc-tune's best.json); default: the shipped gains")
    p.add_argument(
        "--first-swing",
        choices=("left", "right"),
        help="the foot the MPC lifts first from rest (over the config's); give the RL teacher's, which "
        "`merge` prints, so both teachers start one way from the same observation",
    )
    p.add_argument(
        "--first-swing-of",
        metavar="FILE",
        help="lift first the foot most episodes of this dataset lift first from rest (e.g. the RL demos, "
        "as make data does)",
    )
    demo_args(p)
    p.set_defaults(run=_mpc_demos)
