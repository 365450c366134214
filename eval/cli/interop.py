"""Interop: export a policy to ONNX; export a demo dataset to LeRobot and import one back."""

from __future__ import annotations

import argparse

from biro_model.atomic import json_text
from eval.cli.common import fresh_output


def _export(args) -> int:
    from eval.export import export_policy

    fresh_output(args.output, args.overwrite)  # the spec and checkpoint are checked first thing after
    meta = export_policy(args.controller, args.output)
    summary = {"output": str(args.output), "controller": args.controller, **meta["policy"]}
    if args.json:
        print(json_text(summary))
    else:
        policy = meta["policy"]
        sampler = f", {policy['sampler']} {policy['sampler_steps']} steps" if "sampler" in policy else ""
        chunk = f", chunks of {policy['horizon']} executing {policy['execute']}" if policy["horizon"] > 1 else ""
        print(f"wrote {args.output}: {policy['kind']} policy{sampler}{chunk}")
        print(f"run it with: birodiff eval --controller onnx:{args.output}")
    return 0


def _export_data(args) -> int:
    from biro_model.data.lerobot import export_lerobot

    fresh_output(args.output, args.overwrite)
    summary = export_lerobot(args.file, args.output, overwrite=args.overwrite)
    if args.json:
        print(json_text(summary))
    else:
        print(
            f"wrote {args.output}: LeRobot {summary['episodes']} episodes, {summary['frames']} frames at "
            f"{summary['fps']:g} Hz, {summary['tasks']} tasks (LeRobotDataset(repo_id, root={str(args.output)!r}))"
        )
    return 0


def _import_data(args) -> int:
    from biro_model.data.lerobot import import_lerobot

    summary = import_lerobot(args.folder, args.output, overwrite=args.overwrite)
    if args.json:
        print(json_text(summary))
    else:
        print(f"wrote {args.output}: {summary['episodes']} episodes, {summary['frames']} steps")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a policy (diffusion, bc, rl) as an ONNX file with its contract")
    p.add_argument(
        "--controller",
        default="diffusion",
        help="controller spec as for eval, e.g. diffusion:runs/train/best.pt?sampler=ddim&steps=10",
    )
    p.add_argument("--format", choices=["onnx"], default="onnx", help="the export format")
    p.add_argument("-o", "--output", required=True, help="the file to write (.onnx)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_export)

    for name, what, source, output, run in (
        ("export-data", "export a demo dataset as a LeRobot v3 dataset (no video)", ("file", "the demo dataset (.h5)"),
         "the dataset folder to write", _export_data),
        ("import-data", "import a LeRobot dataset that export-data wrote back into a .h5 file",
         ("folder", "the LeRobot dataset folder"), "the demo dataset file to write (.h5)", _import_data),
    ):  # fmt: skip
        p = sub.add_parser(name, help=what)
        p.add_argument(source[0], help=source[1])
        p.add_argument("--format", choices=["lerobot"], default="lerobot", help="the dataset format")
        p.add_argument("-o", "--output", required=True, help=output)
        p.add_argument("--overwrite", action="store_true")
        p.add_argument("--json", action="store_true")
        p.set_defaults(run=run)
