"""``birodiff``: one command, a subcommand per job. It parses arguments and calls library code."""

from __future__ import annotations

import argparse
import json
import os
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


def _ship(args) -> int:
    from eval.ship import add_evaluation, ship_rl, ship_run

    if args.run_path is None:
        if args.evaluation is None or args.controller is None:
            raise ConfigError("ship: expected --run, or --evaluation with --controller to update a manifest")
        print(f"wrote {add_evaluation(args.out, args.evaluation, args.controller)}")
        return 0
    if args.kind == "rl":
        out = ship_rl(args.run_path, args.out, args.command_line)
        if args.evaluation:
            add_evaluation(out, args.evaluation, args.controller or "rl")
    else:
        from eval.startup import StartupCheckConfig

        startup = None if args.no_startup_check else StartupCheckConfig(max_falls=args.startup_max_falls)
        out = ship_run(args.run_path, args.out, args.command_line, args.evaluation, args.controller, startup)
    print(f"shipped {args.run_path} -> {out}")
    return 0


def _bench(args) -> int:
    if args.what == "env":
        from eval.bench_env import bench_env

        result = bench_env(num_envs=args.envs, seconds=args.seconds, seed=args.seed)
        met = result["ratio"] >= result["target_ratio"]
    elif args.what == "data":
        from eval.bench_data import bench_data

        result = bench_data(steps=args.steps, seed=args.seed)
        met = result["merge_s"] <= result["target_merge_s"] and result["load_peak_over_disk"] <= 2.0
    elif args.what == "sampler":
        from eval.bench_models import bench_sampler

        result = bench_sampler(seconds=args.seconds, seed=args.seed)
        met = result["speedup"] >= result["target_speedup"] and result["max_abs_diff"] <= 1e-4
    elif args.what == "train":
        from eval.bench_models import bench_train

        result = bench_train(seconds=args.seconds, seed=args.seed)
        met = result["fraction"] >= result["target_fraction"]
    elif args.what == "mpc":
        from eval.bench_models import bench_mpc

        result = bench_mpc(seconds=max(args.seconds, 5.0), seed=args.seed)
        met = result["step_ms_median"] <= 5.0 and result["step_ms_p99"] <= 20.0
    else:
        from eval.bench_models import bench_rl

        result = bench_rl(num_envs=args.envs if args.envs != 256 else 1024, seed=args.seed)
        met = True
    if args.json:
        print(json.dumps(dict(result, target_met=met), indent=2))
    else:
        for key, value in result.items():
            print(f"{key:32s} {value:,.3f}" if isinstance(value, float) else f"{key:32s} {value}")
        print("target met" if met else "TARGET MISSED")
    return 0


def _merge(args) -> int:
    from biro_model.data.merge import format_summary, merge_datasets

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
    from biro_model.data.io import DatasetReader
    from biro_model.data.merge import format_summary, summarise

    with DatasetReader(args.file, allow_incomplete=args.allow_incomplete) as reader:
        summary = summarise(reader)
        summary["complete"] = reader.metadata["complete"]
        summary["source"] = reader.metadata["source"]
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError as error:
        raise ConfigError(f"expected comma-separated numbers, found {text!r}") from error


def _specs(text: str) -> tuple[str, ...]:
    """Terrain specs separated by ';' or by ',' before a known kind (keys use ',' inside a spec)."""
    from biro_model.terrain_spec import KINDS

    parts, current = [], ""
    for piece in text.replace(";", ",").split(","):
        if piece.split(":")[0].strip() in KINDS and current:
            parts.append(current)
            current = piece
        else:
            current = f"{current},{piece}" if current else piece
    if current:
        parts.append(current)
    return tuple(p.strip() for p in parts if p.strip())


def _spec_values(
    items: list[str], flag: str = "--terrain", what: str = "WEIGHT", example: str = "rough@0.2"
) -> tuple[tuple[str, float], ...]:
    """``["flat@0.5", "rough@0.5"]`` -> ((spec, value), ...), each value > 0; each spec parsed, so a
    typo fails here."""
    from biro_model.terrain_spec import parse_terrain

    out = []
    for item in items:
        spec, sep, number = item.rpartition("@")
        try:
            value = float(number)
        except ValueError:
            value = -1.0
        if not sep or not spec or value <= 0:
            raise ConfigError(f"{flag} {item!r}: expected SPEC@{what} with a {what.lower()} > 0, e.g. {example}")
        parse_terrain(spec)
        out.append((spec, value))
    return tuple(out)


def _mpc_tune(args) -> int:
    from mpc_teacher.config import load_config
    from mpc_teacher.tuning import TuneConfig, tune

    config = TuneConfig(
        cells=_spec_values(args.cell, "--cell", "SPEED", "slope:deg=10.2@1.0") if args.cell else TuneConfig.cells,
        episodes=args.episodes,
        duration=args.duration,
        eval_seed=args.eval_seed,
        trials=args.trials,
        population=args.population,
        seed=args.seed,
        workers=args.workers,
    )
    summary = tune(config, args.out, load_config(args.start) if args.start else None, progress=not args.json)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        cells = ", ".join(
            f"{c['terrain']}@{c['speed']:g}: {c['survival_share']:.0%} alive, {c['speed_mean']:.2f} m/s"
            for c in summary["best_cells"]
        )
        print(
            f"{summary['trials']} candidates in {summary['wall_s']:.0f} s; best score "
            f"{summary['best_score']:.3f} of {summary['max_score']:g} ({cells}); config: {summary['best']} "
            f"(use it: --controller mpc:{summary['best']}, mpc-demos --config {summary['best']})"
        )
    return 0


def _rl_train(args) -> int:
    from dataclasses import replace

    from rl_teacher.config import RLEnvConfig, with_floats
    from rl_teacher.train import TrainConfig, train

    env = replace(RLEnvConfig(), num_envs=args.envs)
    if args.terrain:
        env = replace(env, terrains=_spec_values(args.terrain))
    env = replace(
        env,
        rewards=with_floats(env.rewards, args.reward, "--reward"),
        reward_params=with_floats(env.reward_params, args.reward_param, "--reward-param"),
    )
    config = TrainConfig(
        iterations=args.iterations,
        seed=args.seed,
        out_dir=args.out,
        save_every=args.save_every,
        resume=args.resume,
        env=env,
    )
    summary = train(config, progress=not args.json)
    print(
        json.dumps(summary, indent=2, default=str)
        if args.json
        else f"done: {summary['out_dir']}, {summary['iterations']} iterations, {summary['wall_s']:.0f} s"
    )
    return 0


def _record_config(args):
    from biro_model.data.recorder import RecordConfig

    return RecordConfig(
        speeds=_floats(args.speeds),
        terrains=_specs(args.terrains),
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
    from biro_model.data.recorder import record_demos
    from biro_model.provenance import code_revision
    from rl_teacher.policy import DEFAULT_CHECKPOINT, RLController

    checkpoint = args.checkpoint or str(DEFAULT_CHECKPOINT)
    RLController(checkpoint)  # fail early on a bad checkpoint
    if args.control_hz != 50.0:
        print(f"note: the RL teacher was trained at 50 Hz; recording at {args.control_hz} Hz as asked")
    source = {"kind": "rl", "checkpoint": checkpoint, "code": code_revision()}
    report = record_demos(
        lambda n, rate: RLController(checkpoint),
        _record_config(args),
        args.out,
        source,
        overwrite=args.overwrite,
        progress=not args.json,
        walk=_demo_walk(args),
    )
    _print_record_report(report, args.json)
    return 0


def _print_record_report(report: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(report, indent=2))
        return
    print(f"wrote {report['path']}: {report['steps']} steps")
    for cell in report["short_cells"]:
        print(f"warning: cell {cell}: the controller fell too often to fill it", file=sys.stderr)


def _mpc_demos(args) -> int:
    from functools import partial

    from biro_model.data.recorder import record_demos
    from mpc_teacher.config import MPCConfig, load_config
    from mpc_teacher.controller import demo_source, make_mpc

    config = load_config(args.config) if args.config else MPCConfig()
    report = record_demos(
        partial(make_mpc, config=config),
        _record_config(args),
        args.out,
        demo_source(config),
        overwrite=args.overwrite,
        progress=not args.json,
        walk=_demo_walk(args),
        workers=args.workers,
    )
    _print_record_report(report, args.json)
    return 0


def _train(args) -> int:
    from diffusion.config import TrainConfig
    from diffusion.train import train

    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch,
        lr=args.lr,
        seed=args.seed,
        save_every=args.save_every,
        ema_decay=args.ema,
        obs_noise=args.obs_noise,
    )
    summary = train(
        args.data, args.out, config, kind=args.kind, resume=args.resume, progress=not args.json, init=args.init
    )
    print(json.dumps(summary, indent=2) if args.json else f"done: {summary}")
    return 0


def _eval(args) -> int:
    from pathlib import Path

    from biro_model.perturbations import parse_perturbations
    from eval.controllers import parse_controller
    from eval.evaluate import EvalConfig, evaluate

    controllers = dict(parse_controller(spec, args.seed) for spec in args.controller)
    config = EvalConfig(
        terrains=_specs(args.terrains),
        speeds=_floats(args.speeds),
        episodes=args.episodes,
        duration=args.duration,
        seed=args.seed,
        perturb=parse_perturbations(args.perturb),
    )
    out = Path(args.out)
    sweeps = tuple(args.sweep or ())
    results = evaluate(
        controllers,
        config,
        progress=not args.json,
        sweeps=sweeps,
        video_dir=out / "videos" if args.video else None,
        video_format=args.video or "mp4",
        workers=args.workers or os.cpu_count(),
    )
    results["command"] = "birodiff " + " ".join(sys.argv[1:])
    return _print_results(results, out, args.json)


def _print_results(results: dict, out, as_json: bool) -> int:
    from eval.report import table_markdown, write_outputs

    paths = write_outputs(results, out)
    if as_json:
        print(json.dumps({"cells": results["cells"], "out": str(out)}, indent=2))
    else:
        print(table_markdown(results))
        print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def _report(args) -> int:
    from pathlib import Path

    from eval.report import combine_results

    return _print_results(combine_results(args.results), Path(args.out), args.json)


def _pipeline(args) -> int:
    from eval.pipeline import run_pipeline
    from eval.report import table_markdown
    from eval.startup import describe

    results = run_pipeline(args.preset, args.out, seed=args.seed, progress=not args.json)
    if args.json:
        print(json.dumps({"cells": results["cells"], "pipeline": results["pipeline"]}, indent=2, default=str))
    else:
        print(table_markdown(results))
        print(describe(results["pipeline"]["startup_check"]))
        print(f"pipeline {args.preset}: {results['pipeline']['total_s']:.0f} s, outputs in {args.out}")
    return 0


def _dagger(args) -> int:
    from dataclasses import replace

    from eval.controllers import DEFAULTS
    from eval.dagger import DaggerConfig, dagger

    kind, _, path = args.teacher.partition(":")
    if kind != "rl":
        raise ConfigError(
            f"--teacher {args.teacher!r}: only the RL teacher (rl[:CKPT]) labels states it did not produce "
            "(the MPC teacher's action depends on the gait state of the episode it walked itself)"
        )
    defaults = DaggerConfig()
    config = DaggerConfig(
        rounds=args.rounds,
        beta0=args.beta0,
        beta_decay=args.beta_decay,
        terrains=_specs(args.terrains),
        speeds=_floats(args.speeds),
        steps_per_cell=args.steps,
        episode_s=args.episode_s,
        num_envs=args.envs,
        perturb=args.perturb,
        train=replace(defaults.train, epochs=args.epochs, lr=args.lr, obs_noise=args.obs_noise, lr_warmup_steps=10),
        seed=args.seed,
    )
    summary = dagger(
        args.student or str(DEFAULTS["diffusion"]),
        path or str(DEFAULTS["rl"]),
        args.demos,
        args.out,
        config,
        progress=not args.json,
        log=(lambda *a, **k: None) if args.json else print,
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"done: {summary['out_dir']}; final student {summary['student']}")
    return 0


def _robustness(args) -> int:
    from pathlib import Path

    from biro_model.atomic import write_json, write_text
    from eval.controllers import parse_controller
    from eval.robustness import PERTURBATIONS, RobustnessConfig, robustness, table_markdown

    controllers = dict(parse_controller(spec, args.seed) for spec in args.controller)
    config = RobustnessConfig(
        terrains=_specs(args.terrains),
        speeds=_floats(args.speeds),
        episodes=args.episodes,
        duration=args.duration,
        seed=args.seed,
        perturbations=tuple(args.perturbations.split(",")) if args.perturbations else tuple(PERTURBATIONS),
    )
    result = robustness(controllers, config, progress=not args.json, workers=args.workers)
    out = Path(args.out)
    write_json(out / "results.json", result)
    write_text(out / "table.md", table_markdown(result))
    print(json.dumps(result, indent=2) if args.json else table_markdown(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from diffusion.config import TrainConfig as DiffusionTrainConfig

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

    p = sub.add_parser("rl-train", help="train the PPO teacher (rsl-rl-lib) in MuJoCo")
    p.add_argument("--iterations", type=int, default=1100)
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/rl")
    p.add_argument("--save-every", type=int, default=50)
    p.add_argument("--resume", help="checkpoint to continue from (e.g. runs/rl/latest.pt)")
    p.add_argument(
        "--terrain",
        action="append",
        metavar="SPEC@WEIGHT",
        help="a training terrain and its share of the robots (repeat; shares sum to 1); "
        "default: flat and 5.7/10.2/14 deg slopes",
    )
    p.add_argument("--reward", default="", help="reward scales to set, e.g. feet_clearance=-2 (rl_teacher/config.py)")
    p.add_argument("--reward-param", default="", help="reward parameters, e.g. foot_clearance_target=0.08")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_rl_train)

    def demo_args(p):
        p.add_argument("--speeds", default="0.3,1.0")
        p.add_argument("--terrains", default="flat,slope:deg=5.7,slope:deg=10.2")
        p.add_argument("--steps", type=int, default=2000, help="steps per (speed, terrain) cell")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--action-noise", type=float, default=0.0, help="DART noise std on executed actions (rad)")
        p.add_argument(
            "--noise-backoff",
            type=float,
            default=None,
            metavar="RATE",
            help="halve a cell's DART noise after a round of episodes in which more than RATE of the robots fell",
        )
        p.add_argument("--control-hz", type=float, default=50.0)
        p.add_argument("--envs", type=int, default=16, help="robots in parallel per cell")
        p.add_argument("--episode-s", type=float, default=20.0)
        p.add_argument("--perturb", default="", help="env perturbations while recording, e.g. push=0.3,push_every=2")
        p.add_argument("--out", required=True)
        p.add_argument("--overwrite", action="store_true")
        p.add_argument("--json", action="store_true")

    p = sub.add_parser("rl-demos", help="record demonstrations of the RL teacher")
    p.add_argument("--checkpoint")
    demo_args(p)
    p.set_defaults(run=_rl_demos)

    p = sub.add_parser("mpc-demos", help="record demonstrations of the optimal-control teacher")
    p.add_argument("--workers", type=int, default=2, help="cells recorded in parallel processes")
    p.add_argument("--config", help="MPCConfig JSON (e.g. mpc-tune's best.json); default: the shipped gains")
    demo_args(p)
    p.set_defaults(run=_mpc_demos)

    p = sub.add_parser("mpc-tune", help="search the optimal-control teacher's gains, scored closed loop")
    p.add_argument(
        "--cell",
        action="append",
        help="TERRAIN@SPEED (repeatable, hardest first); default: slope:deg=10.2@1.0 slope:deg=5.7@1.0 flat@1.0",
    )
    p.add_argument("--trials", type=int, default=160, help="candidates in all")
    p.add_argument("--population", type=int, default=10, help="candidates per generation")
    p.add_argument("--episodes", type=int, default=4, help="robots per cell")
    p.add_argument("--duration", type=float, default=25.0, help="s per episode")
    p.add_argument("--eval-seed", type=int, default=100, help="episode seed of the cells")
    p.add_argument("--seed", type=int, default=3, help="the search's random stream")
    p.add_argument("--workers", type=int, default=2, help="candidates scored in parallel processes")
    p.add_argument("--start", help="MPCConfig JSON to start from; default: the shipped gains")
    p.add_argument("--out", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_mpc_tune)

    p = sub.add_parser("train", help="train the diffusion policy (or the BC baseline) on demos")
    p.add_argument("--data", required=True)
    p.add_argument("--kind", choices=["diffusion", "bc"], default="diffusion")
    defaults = DiffusionTrainConfig()
    p.add_argument("--epochs", type=int, default=defaults.epochs, help="passes over the training split (%(default)s)")
    p.add_argument("--batch", type=int, default=defaults.batch_size, help="samples per step (%(default)s)")
    p.add_argument("--lr", type=float, default=defaults.lr, help="Adam learning rate (%(default)s)")
    p.add_argument("--ema", type=float, default=defaults.ema_decay, help="EMA decay, 0 = off (%(default)s)")
    p.add_argument("--seed", type=int, default=defaults.seed)
    p.add_argument("--save-every", type=int, default=defaults.save_every, help="epochs between checkpoints")
    p.add_argument(
        "--obs-noise",
        type=float,
        default=defaults.obs_noise,
        help="noisy observations with clean labels: noise scale as the env's obs_noise (%(default)s = off)",
    )
    p.add_argument("--out", required=True)
    p.add_argument("--resume", help="continue this run's checkpoint (OUT/latest.pt)")
    p.add_argument("--init", metavar="CKPT", help="fine-tune from this checkpoint's weights and normaliser")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_train)

    from eval.dagger import DaggerConfig

    dg = DaggerConfig()
    p = sub.add_parser("dagger", help="DAgger rounds: the student walks, the RL teacher labels, the student fine-tunes")
    p.add_argument("--student", help="diffusion checkpoint to start from (default: the shipped merged-data policy)")
    p.add_argument("--teacher", default="rl", help="the labelling teacher, rl[:CKPT] (default: the shipped one)")
    p.add_argument("--demos", nargs="+", required=True, help="the student's original demo dataset(s), aggregated")
    p.add_argument("--rounds", type=int, default=dg.rounds, help="%(default)s")
    p.add_argument("--beta0", type=float, default=dg.beta0, help="teacher share of actions in round 1 (%(default)s)")
    p.add_argument("--beta-decay", type=float, default=dg.beta_decay, help="beta factor per round (%(default)s)")
    p.add_argument("--terrains", default=",".join(dg.terrains), help="cells walked each round (%(default)s)")
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in dg.speeds), help="%(default)s")
    p.add_argument("--steps", type=int, default=dg.steps_per_cell, help="labelled steps per cell and round")
    p.add_argument("--episode-s", type=float, default=dg.episode_s, help="%(default)s")
    p.add_argument("--envs", type=int, default=dg.num_envs, help="robots in parallel per cell (%(default)s)")
    p.add_argument("--perturb", default=dg.perturb, help="perturbations of the rounds, e.g. obs_noise=1,push=0.5")
    p.add_argument("--epochs", type=int, default=dg.train.epochs, help="fine-tune epochs per round (%(default)s)")
    p.add_argument("--lr", type=float, default=dg.train.lr, help="fine-tune learning rate (%(default)s)")
    p.add_argument("--obs-noise", type=float, default=dg.train.obs_noise, help="training noise augmentation")
    p.add_argument("--seed", type=int, default=dg.seed)
    p.add_argument("--out", required=True, help="run folder; the same --out and options continue a killed run")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_dagger)

    from eval.robustness import PERTURBATIONS, RobustnessConfig

    rc = RobustnessConfig()
    p = sub.add_parser("robustness", help="controllers under each env perturbation beside a baseline (the first)")
    p.add_argument("--controller", action="append", required=True, help="repeat; the first is the baseline")
    p.add_argument("--terrains", default=",".join(rc.terrains), help="%(default)s")
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in rc.speeds), help="%(default)s")
    p.add_argument("--episodes", type=int, default=rc.episodes, help="per cell (%(default)s)")
    p.add_argument("--duration", type=float, default=rc.duration, help="s per episode (%(default)s)")
    p.add_argument(
        "--perturbations", default="", help=f"names, comma-separated (default all: {', '.join(PERTURBATIONS)})"
    )
    p.add_argument("--seed", type=int, default=rc.seed)
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--out", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_robustness)

    p = sub.add_parser("eval", help="closed-loop evaluation of controllers on terrains and speeds")
    p.add_argument(
        "--controller",
        action="append",
        required=True,
        help="rl[:CKPT], diffusion[:CKPT][?sampler=ddim&steps=10], bc, mpc[:CONFIG.json], stand",
    )
    p.add_argument("--terrains", default="flat,slope:deg=5.7,slope:deg=10.2")
    p.add_argument("--speeds", default="0.3,1.0")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--perturb", default="", help="e.g. friction=0.5:1.25,push=0.5,obs_noise=1,delay=1")
    p.add_argument("--sweep", action="append", help="find the hardest value survived, e.g. slope:deg=0..25:1")
    p.add_argument(
        "--video",
        nargs="?",
        const="mp4",
        choices=["mp4", "gif"],
        help="a video of episode 0 of every cell under OUT/videos (mp4, or gif)",
    )
    p.add_argument("--workers", type=int, default=0, help="cells in parallel processes (0: one per core)")
    p.add_argument("--out", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_eval)

    p = sub.add_parser("report", help="one table and plot from several eval results.json of one protocol")
    p.add_argument("results", nargs="+", help="results.json files written by birodiff eval")
    p.add_argument("--out", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_report)

    p = sub.add_parser("pipeline", help="demos -> merge -> train -> evaluate, with embedded defaults")
    p.add_argument("--preset", choices=["smoke", "quick", "paper"], default="quick")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/pipeline")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_pipeline)

    p = sub.add_parser("ship", help="make a shipped checkpoint folder (policy + manifest) from a run")
    p.add_argument("--run", dest="run_path", help="training folder (its best.pt) or a .pt (rl: model_N.pt)")
    p.add_argument("--out", required=True, help="the shipped folder, e.g. checkpoints/diffusion_merged")
    p.add_argument("--kind", choices=["diffusion", "rl"], default="diffusion", help="diffusion covers bc too")
    p.add_argument("--command-line", default="", help="the command that trained the run, for the manifest")
    p.add_argument("--evaluation", help="an eval results.json whose cells go into the manifest")
    p.add_argument("--controller", help="the controller's name in that results.json")
    p.add_argument(
        "--startup-max-falls",
        type=int,
        default=0,
        help="start-up check (10 robots x 3 s on flat at 0.3 and 1.0 m/s, run before shipping a learned "
        "policy): the most robots per speed allowed to fall (default 0)",
    )
    p.add_argument("--no-startup-check", action="store_true", help="ship without the start-up check")
    p.set_defaults(run=_ship)

    p = sub.add_parser("bench", help="benchmarks")
    p.add_argument("what", choices=["env", "data", "sampler", "train", "rl", "mpc"])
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
