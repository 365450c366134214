"""The student: train (with `--noise-labels`), ship, pipeline; it registers the seed study's and
DAgger's commands beside them."""

from __future__ import annotations

import argparse

from biro_model.atomic import json_text
from biro_model.errors import ConfigError
from eval.cli import dagger as dagger_cli
from eval.cli import seed_study as seed_study_cli
from eval.cli.common import (
    add_backend,
    add_network_option,
    add_noise_labels_option,
    add_split_seed_option,
    backend_of,
    fresh_output,
    network_config,
    train_config,
)


def _train(args) -> int:
    from diffusion.train import train

    config = train_config(args, seed=args.seed, save_every=args.save_every, noise_labels=args.noise_labels)
    from biro_model.devices import check_precision, resolve_device

    check_precision(args.precision, resolve_device(args.device))  # before any work
    if args.seeds:
        return _train_seeds(args, config)
    teacher = _noise_teacher(args)
    if args.continue_run:
        return _continue(args, config, teacher)
    if not args.resume:
        fresh_output(args.out, args.overwrite, "--resume OUT/latest.pt to continue, or --overwrite")
    if args.resume and args.init:
        raise ConfigError("train: --resume continues a run, --init starts a new one from weights; give one")
    if args.other_data and not args.resume:
        raise ConfigError("train: --other-data only applies with --resume")
    model_cfg = _asked_network(args, args.resume or args.init)
    summary = train(
        args.data,
        args.out,
        config,
        kind=args.kind,
        resume=args.resume,
        progress=not args.json,
        init=args.init,
        other_data=args.other_data,
        model_cfg=model_cfg,
        tensorboard=args.tensorboard,
        teacher=teacher,
    )
    print(json_text(summary, indent=2) if args.json else f"done: {summary}")
    return 0


def _noise_teacher(args):
    """--noise-labels teacher: the --teacher (default the shipped RL teacher) that labels the noisy
    observations; None for clean labels."""
    checkpoint = _noise_teacher_checkpoint(args)
    if checkpoint is None:
        return None
    from eval.relabel import noise_teacher

    return noise_teacher(checkpoint)


def _noise_teacher_checkpoint(args) -> str | None:
    """The RL checkpoint of --teacher with --noise-labels teacher; None for clean labels."""
    if args.noise_labels != "teacher":
        if args.teacher:
            raise ConfigError("train: --teacher labels noisy observations; it applies only with --noise-labels teacher")
        return None
    return dagger_cli.labelling_teacher(args.teacher or "rl")


def _asked_network(args, base: str | None):
    """A new run: the network asked for. A continued or fine-tuned run (from ``base``) keeps its
    checkpoint's sizes and chunks (None): --net is refused with it, and chunk flags given must
    agree with the checkpoint's."""
    if base and args.net:
        raise ConfigError(f"train: --net sets a new network; {base} keeps its own (drop --net)")
    if not base:
        return network_config(args)
    if (args.horizon, args.execute) != (1, 1):
        from dataclasses import replace

        from diffusion import checkpoint

        return replace(checkpoint.config_of(checkpoint.read_payload(base)), horizon=args.horizon, execute=args.execute)
    return None


def _continue(args, config, teacher) -> int:
    """train --continue: OUT's run of these settings continued, kept when finished, or started."""
    from diffusion.continuation import continue_training

    if args.resume or args.other_data:
        raise ConfigError("train --continue: finds OUT's run itself; drop --resume / --other-data")
    model_cfg = _asked_network(args, args.init)
    summary = continue_training(
        args.data,
        args.out,
        config,
        kind=args.kind,
        model_cfg=model_cfg,
        init=args.init,
        progress=not args.json,
        tensorboard=args.tensorboard,
        replace_other=args.overwrite,
        teacher=teacher,
    )
    print(json_text(summary, indent=2) if args.json else f"done ({summary['continued']}): {summary}")
    return 0


def _train_seeds(args, config) -> int:
    """train --seeds: the same recipe under each seed, into OUT/seed_<s>/ (a done seed is kept)."""
    from eval.seed_study import parse_seeds, train_seeds

    if args.resume or args.init or args.tensorboard or args.continue_run:
        raise ConfigError(
            "train --seeds: trains new runs (a done seed is kept); --resume, --continue, --init and --tensorboard "
            "apply to one run"
        )
    seeds = parse_seeds(args.seeds)
    model = network_config(args)
    from diffusion.objective import check_noise_labels

    check_noise_labels(config, args.noise_labels == "teacher")  # before any seed trains
    teacher = _noise_teacher_checkpoint(args)
    backend = backend_of(args)
    summaries = train_seeds(args.data, args.out, seeds, config, args.kind, model, backend, not args.json, teacher)
    if args.json:
        print(json_text(summaries, indent=2))
    else:
        for seed, summary in summaries.items():
            print(
                f"seed {seed}: best val {summary['best_val_mse']:.5f}, {summary['wall_s']:.0f} s, {summary['out_dir']}"
            )
    return 0


def _ship(args) -> int:
    from eval.ship import add_evaluation, ship_rl, ship_run

    if args.run_path is None:
        if args.evaluation is None or args.controller is None:
            raise ConfigError("ship: expected --run, or --evaluation with --controller to update a manifest")
        print(f"wrote {add_evaluation(args.out, args.evaluation, args.controller)}")
        return 0
    fresh_output(args.out, args.overwrite)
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


def _pipeline(args) -> int:
    from eval.pipeline import run_pipeline
    from eval.report import table_markdown
    from eval.startup import describe

    results = run_pipeline(args.preset, args.out, seed=args.seed, progress=not args.json)
    if args.json:
        print(json_text({"cells": results["cells"], "pipeline": results["pipeline"]}, indent=2, default=str))
    else:
        print(table_markdown(results))
        print(describe(results["pipeline"]["startup_check"]))
        print(f"pipeline {args.preset}: {results['pipeline']['total_s']:.0f} s, outputs in {args.out}")
        from eval.pipeline import PRESETS

        if PRESETS[args.preset].note:
            print(f"note: {PRESETS[args.preset].note}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    _register_train(sub)

    seed_study_cli.register(sub)
    dagger_cli.register(sub)

    p = sub.add_parser("ship", help="make a shipped checkpoint folder (policy + manifest) from a run")
    p.add_argument("--run", dest="run_path", help="training folder (its best.pt) or a .pt (rl: model_N.pt)")
    p.add_argument("--out", required=True, help="the shipped folder, e.g. checkpoints/diffusion_merged")
    p.add_argument("--overwrite", action="store_true", help="replace an existing shipped folder")
    p.add_argument("--kind", choices=["diffusion", "rl"], default="diffusion", help="diffusion covers bc too")
    p.add_argument("--command-line", default="", help="the command that trained the run, for the manifest")
    p.add_argument("--evaluation", help="an eval results.json whose cells go into the manifest")
    p.add_argument("--controller", help="the controller's name in that results.json")
    p.add_argument(
        "--startup-max-falls",
        type=int,
        default=0,
        help="start-up check (10 robots x 3 s on flat at 0.3 and 1.0 m/s, run before shipping a learned "
        "policy): the most robots per speed allowed to fall",
    )
    p.add_argument("--no-startup-check", action="store_true", help="ship without the start-up check")
    p.set_defaults(run=_ship)

    p = sub.add_parser("pipeline", help="demos -> merge -> train -> evaluate, with embedded defaults")
    p.add_argument("--preset", choices=["smoke", "quick", "paper"], default="quick", help="sizes of every stage")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/pipeline", help="run folder")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_pipeline)


def _register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the diffusion policy (or the BC baseline) on demos")
    p.add_argument("--data", required=True, help="the demo dataset (.h5), e.g. merged")
    p.add_argument("--kind", choices=["diffusion", "bc"], default="diffusion", help="the policy to train")
    from diffusion.config import DiffusionConfig
    from diffusion.config import TrainConfig as DiffusionTrainConfig

    defaults = DiffusionTrainConfig()
    p.add_argument("--epochs", type=int, default=defaults.epochs, help="passes over the training split (%(default)s)")
    p.add_argument("--batch", type=int, default=defaults.batch_size, help="samples per step (%(default)s)")
    p.add_argument("--lr", type=float, default=defaults.lr, help="Adam learning rate (%(default)s)")
    p.add_argument("--ema", type=float, default=defaults.ema_decay, help="EMA decay, 0 = off (%(default)s)")
    p.add_argument("--seed", type=int, default=defaults.seed)
    p.add_argument("--save-every", type=int, default=defaults.save_every, help="epochs between checkpoints")
    add_split_seed_option(p)
    net = DiffusionConfig()
    p.add_argument("--horizon", type=int, default=net.horizon, help="actions per sample, an action chunk")
    p.add_argument("--execute", type=int, default=net.execute, help="actions of a chunk executed before resampling")
    add_network_option(p)
    p.add_argument(
        "--obs-noise",
        type=float,
        default=defaults.obs_noise,
        help="noisy observations during training: noise scale as the env's obs_noise (%(default)s = off)",
    )
    add_noise_labels_option(p)
    p.add_argument("--teacher", help="with --noise-labels teacher: the labelling teacher, rl[:CKPT] (default rl)")
    p.add_argument("--out", required=True, help="run folder (latest.pt, best.pt, curve.csv/png)")
    p.add_argument("--resume", help="continue this run's checkpoint (OUT/latest.pt)")
    p.add_argument(
        "--continue",
        dest="continue_run",
        action="store_true",
        help="continue OUT's run of these settings where it stopped (a finished one is kept), or start it; "
        "with --overwrite, a run of other settings in OUT is trained again from the start",
    )
    p.add_argument(
        "--other-data",
        action="store_true",
        help="with --resume: continue on a dataset other than the run's (refused by default: arrays digest)",
    )
    p.add_argument("--tensorboard", metavar="DIR", help="also write the curve as TensorBoard scalars into DIR")
    p.add_argument("--device", default=defaults.device, help="auto (CUDA when present), cpu or cuda")
    p.add_argument(
        "--precision",
        choices=["fp32", "bf16"],
        default=defaults.precision,
        help="bf16: autocast (GPUs, AMX CPUs)",
    )
    p.add_argument("--init", metavar="CKPT", help="fine-tune from this checkpoint's weights and normaliser")
    p.add_argument("--seeds", help="train one run per seed (comma-separated) into OUT/seed_<s>/, done seeds kept")
    add_backend(p, 1, "with --seeds: trainings in parallel processes")
    p.add_argument("--overwrite", action="store_true", help="train into an existing non-empty --out")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_train)
