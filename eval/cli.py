"""``birodiff``: one command, a subcommand per job. It parses arguments and calls library code."""

from __future__ import annotations

import argparse
import json
import sys

from biro_model.errors import ConfigError


def _model_check(args) -> int:
    from biro_model.model_check import format_rows, run_model_check

    rows = run_model_check(configurations=args.configs, seed=args.seed)
    ok = all(r.ok for r in rows)
    if args.json:
        print(json.dumps({"ok": ok, "checks": [dict(vars(r), ok=r.ok) for r in rows]}, indent=2))
    else:
        print(format_rows(rows))
        print("\nPinocchio and MuJoCo agree." if ok else "\nMISMATCH between Pinocchio and MuJoCo.")
    return 0 if ok else 1


def _terrain_render(args) -> int:
    from biro_model.render import render_terrain
    from biro_model.scene import build_scene

    path = render_terrain(build_scene(terrain=args.spec), args.output, args.width, args.height)
    print(f"wrote {path}")
    return 0


def _rollout(args) -> int:
    from eval.rollout import as_dict, rollout_stand

    result = rollout_stand(args.terrain, args.seconds, args.seed, args.video)
    if args.json:
        print(json.dumps(as_dict(result), indent=2))
    else:
        print(
            f"stand on {args.terrain}: survived {result.survival_s:.2f} s of {args.seconds} s, "
            f"fall cause: {result.fall_cause}" + (f", video {args.video}" if args.video else "")
        )
    return 0


def _bench(args) -> int:
    if args.what == "env":
        from eval.bench_env import bench_env

        result = bench_env(num_envs=args.envs, seconds=args.seconds, seed=args.seed)
        met = result["ratio"] >= result["target_ratio"]
    else:
        from eval.bench_data import bench_data

        result = bench_data(steps=args.steps, seed=args.seed)
        met = result["merge_s"] <= result["target_merge_s"] and result["load_peak_over_disk"] <= 2.0
    if args.json:
        print(json.dumps(dict(result, target_met=met), indent=2))
    else:
        for key, value in result.items():
            print(f"{key:32s} {value:,.3f}" if isinstance(value, float) else f"{key:32s} {value}")
        print("target met" if met else "TARGET MISSED")
    return 0


def _merge(args) -> int:
    from biro_model.dataset_merge import format_summary, merge_datasets

    report = merge_datasets(args.inputs, args.output, balance=args.balance, overwrite=args.overwrite)
    if args.json:
        print(
            json.dumps(
                {
                    "output": report.output,
                    "episodes": report.episodes,
                    "steps": report.steps,
                    "dropped": [vars(d) for d in report.dropped],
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
    from biro_model.dataset_io import DatasetReader
    from biro_model.dataset_merge import format_summary, summarise

    with DatasetReader(args.file, allow_incomplete=args.allow_incomplete) as reader:
        summary = summarise(reader)
        summary["complete"] = reader.metadata["complete"]
        summary["source"] = reader.metadata["source"]
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="birodiff", description="BiRoDiff: diffusion policies for bipedal walking")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("model-check", help="compare the Pinocchio and MuJoCo models of the robot")
    p.add_argument("--configs", type=int, default=25, help="random configurations to compare (default 25)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_model_check)

    p = sub.add_parser("terrain-render", help="render a terrain with the robot standing on it")
    p.add_argument("spec", help="terrain spec, KIND[:key=value,...], e.g. slope:deg=10.2")
    p.add_argument("-o", "--output", required=True, help="PNG file")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.set_defaults(run=_terrain_render)

    p = sub.add_parser("rollout", help="hold the default pose under PD (the no-controller baseline)")
    p.add_argument("--terrain", default="flat")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", help="MP4 or GIF file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_rollout)

    p = sub.add_parser("merge", help="merge demo datasets with alignment checks")
    p.add_argument("inputs", nargs="+", help="input datasets (.h5)")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--balance", choices=["none", "source", "cell"], default="none")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_merge)

    p = sub.add_parser("data-info", help="summary of one demo dataset")
    p.add_argument("file")
    p.add_argument("--allow-incomplete", action="store_true", help="read a killed job's .partial file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_data_info)

    p = sub.add_parser("bench", help="benchmarks")
    p.add_argument("what", choices=["env", "data"])
    p.add_argument("--steps", type=int, default=500_000, help="bench data: total steps of the pair")
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except ConfigError as error:
        print(f"birodiff {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
