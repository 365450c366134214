"""The robot and its terrains: model-check, terrain-render, rollout."""

from __future__ import annotations

import argparse

from biro_model.atomic import json_text


def _model_check(args) -> int:
    from biro_model.model_check import format_rows, run_model_check

    rows = run_model_check(configurations=args.configs, seed=args.seed)
    ok = all(r.ok for r in rows)
    if args.json:
        print(json_text({"ok": ok, "checks": [dict(vars(r), ok=r.ok) for r in rows]}, indent=2))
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
        print(json_text(as_dict(result), indent=2))
    else:
        print(
            f"stand on {args.terrain}: survived {result.survival_s:.2f} s of {args.seconds} s, "
            f"fall cause: {result.fall_cause}" + (f", video {args.video}" if args.video else "")
        )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model-check", help="compare the Pinocchio and MuJoCo models of the robot")
    p.add_argument("--configs", type=int, default=25, help="random configurations to compare")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_model_check)

    p = sub.add_parser("terrain-render", help="render a terrain with the robot standing on it")
    p.add_argument("spec", help="terrain spec, KIND[:key=value,...], e.g. slope:deg=10.2")
    p.add_argument("-o", "--output", required=True, help="PNG file")
    p.add_argument("--width", type=int, default=1280, help="image width, px")
    p.add_argument("--height", type=int, default=720, help="image height, px")
    p.set_defaults(run=_terrain_render)

    p = sub.add_parser("rollout", help="hold the default pose under PD (the no-controller baseline)")
    p.add_argument("--terrain", default="flat", help="terrain spec, KIND[:key=value,...]")
    p.add_argument("--seconds", type=float, default=3.0, help="rollout length, s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", help="MP4 or GIF file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_rollout)
