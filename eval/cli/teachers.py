"""The teachers: rl-train, mpc-tune."""

from __future__ import annotations

import argparse

from biro_model.atomic import json_text
from eval.cli.common import add_backend, spec_values


def _rl_train(args) -> int:
    from dataclasses import replace

    from biro_model.devices import resolve_device
    from biro_model.perturbations import parse_perturbations
    from rl_teacher.config import RLEnvConfig, with_floats
    from rl_teacher.train import TrainConfig, train

    resolve_device(args.device)  # a missing GPU fails before any work
    env = RLEnvConfig()
    env = replace(
        env,
        num_envs=args.envs,
        randomisation_ramp=args.randomisation_ramp,
        perturb=parse_perturbations(args.randomisation, env.perturb),  # the terms given, over the teacher's
    )
    if args.terrain:
        env = replace(env, terrains=spec_values(args.terrain))
    env = replace(
        env,
        rewards=with_floats(env.rewards, args.reward, "--reward"),
        reward_params=with_floats(env.reward_params, args.reward_param, "--reward-param"),
    )
    config = TrainConfig(
        iterations=args.iterations,
        seed=args.seed,
        out_dir=args.out,
        tensorboard=args.tensorboard,
        device=args.device,
        save_every=args.save_every,
        resume=args.resume,
        env=env,
    )
    summary = train(config, progress=not args.json)
    print(
        json_text(summary, default=str)
        if args.json
        else f"done: {summary['out_dir']}, {summary['iterations']} iterations, {summary['wall_s']:.0f} s"
    )
    return 0


def _mpc_tune(args) -> int:
    from biro_model.parallel import check_ray
    from mpc_teacher.config import load_config
    from mpc_teacher.tuning import TuneConfig, tune

    config = TuneConfig(
        cells=spec_values(args.cell, "--cell", "SPEED", "slope:deg=10.2@1.0") if args.cell else TuneConfig.cells,
        episodes=args.episodes,
        duration=args.duration,
        eval_seed=args.eval_seed,
        trials=args.trials,
        population=args.population,
        seed=args.seed,
        workers=args.workers,
    )
    if args.ray:
        check_ray()
    start = load_config(args.start) if args.start else None
    summary = tune(config, args.out, start, progress=not args.json, ray=args.ray)
    if args.json:
        print(json_text(summary, indent=2))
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


def register(sub: argparse._SubParsersAction) -> None:
    from rl_teacher.train import TrainConfig as RLTrainConfig

    rl = RLTrainConfig()
    p = sub.add_parser("rl-train", help="train the PPO teacher (rsl-rl-lib) in MuJoCo")
    p.add_argument("--iterations", type=int, default=rl.iterations, help="PPO iterations (%(default)s)")
    p.add_argument("--envs", type=int, default=rl.env.num_envs, help="robots (%(default)s)")
    p.add_argument("--seed", type=int, default=rl.seed)
    p.add_argument("--out", default=rl.out_dir, help="%(default)s")
    p.add_argument(
        "--tensorboard", metavar="DIR", help="also write the curve (losses, reward terms) as TensorBoard scalars"
    )
    p.add_argument("--device", default=rl.device, help="auto (CUDA when present), cpu or cuda")
    p.add_argument("--save-every", type=int, default=rl.save_every, help="iterations between checkpoints")
    p.add_argument("--resume", help="checkpoint to continue from (e.g. runs/rl/latest.pt)")
    p.add_argument(
        "--terrain",
        action="append",
        metavar="SPEC@WEIGHT",
        help="a training terrain and its share of the robots (repeat; shares sum to 1); "
        "default: flat and 5.7/10.2/14 deg slopes",
    )
    p.add_argument(
        "--randomisation-ramp",
        type=int,
        default=rl.env.randomisation_ramp,
        metavar="N",
        help="PPO iterations over which the domain randomisation grows from none to full "
        "(%(default)s; 0: full from the start)",
    )
    p.add_argument(
        "--randomisation",
        default="",
        metavar="TERMS",
        help="domain randomisation terms to set over the teacher's (rl_teacher/config.py), e.g. push_every=4 "
        "or push=0,delay=0 (friction=LO:HI, mass=LO:HI kg, push m/s, push_every s, obs_noise, delay=N or LO:HI)",
    )
    p.add_argument("--reward", default="", help="reward scales to set, e.g. feet_clearance=-2 (rl_teacher/config.py)")
    p.add_argument("--reward-param", default="", help="reward parameters, e.g. foot_clearance_target=0.08")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_rl_train)

    from mpc_teacher.tuning import TuneConfig

    tc = TuneConfig()
    p = sub.add_parser("mpc-tune", help="search the optimal-control teacher's gains, scored closed loop")
    p.add_argument(
        "--cell",
        action="append",
        help="TERRAIN@SPEED (repeatable, hardest first); default: slope:deg=10.2@1.0 slope:deg=5.7@1.0 flat@1.0",
    )
    p.add_argument("--trials", type=int, default=tc.trials, help="candidates in all (%(default)s)")
    p.add_argument("--population", type=int, default=tc.population, help="candidates per generation (%(default)s)")
    p.add_argument("--episodes", type=int, default=tc.episodes, help="robots per cell (%(default)s)")
    p.add_argument("--duration", type=float, default=tc.duration, help="s per episode (%(default)s)")
    p.add_argument("--eval-seed", type=int, default=tc.eval_seed, help="episode seed of the cells (%(default)s)")
    p.add_argument("--seed", type=int, default=tc.seed, help="the search's random stream (%(default)s)")
    add_backend(p, tc.workers, "candidates scored in parallel processes (%(default)s)")
    p.add_argument("--start", help="MPCConfig JSON to start from; default: the shipped gains")
    p.add_argument("--out", required=True, help="search folder (trials.jsonl, best.json)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_mpc_tune)
