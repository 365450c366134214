"""The student: train, seed-study, ship, pipeline."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from biro_model.atomic import json_text
from biro_model.errors import ConfigError
from eval.cli import dagger as dagger_cli
from eval.cli.common import add_backend, add_network_option, backend_of, floats, fresh_output, specs

if TYPE_CHECKING:
    from eval.dagger import DaggerConfig


def _train_config(args, **fields):
    """The recipe options train and seed-study share, as a TrainConfig."""
    from diffusion.config import TrainConfig

    return TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch,
        lr=args.lr,
        ema_decay=args.ema,
        obs_noise=args.obs_noise,
        device=args.device,
        precision=args.precision,
        **fields,
    )


def network_config(args):
    """The network of a new run: --horizon/--execute and the --net sizes over the paper's."""
    from diffusion.config import DiffusionConfig, parse_network

    return DiffusionConfig(horizon=args.horizon, execute=args.execute, **parse_network(args.net))


def _train(args) -> int:
    from diffusion.train import train

    config = _train_config(args, seed=args.seed, save_every=args.save_every)
    from biro_model.devices import check_precision, resolve_device

    check_precision(args.precision, resolve_device(args.device))  # before any work
    if args.seeds:
        return _train_seeds(args, config)
    if args.continue_run:
        return _continue(args, config)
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
    )
    print(json_text(summary, indent=2) if args.json else f"done: {summary}")
    return 0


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


def _continue(args, config) -> int:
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
    summaries = train_seeds(args.data, args.out, seeds, config, args.kind, model, backend_of(args), not args.json)
    if args.json:
        print(json_text(summaries, indent=2))
    else:
        for seed, summary in summaries.items():
            print(
                f"seed {seed}: best val {summary['best_val_mse']:.5f}, {summary['wall_s']:.0f} s, {summary['out_dir']}"
            )
    return 0


def study_dagger_config(args) -> DaggerConfig | None:
    """seed-study's --dagger options as the DaggerConfig each seed's rounds follow (None without
    --dagger): `birodiff dagger`'s recipe, or with --delay-stage the rounds that stage starts from."""
    from dataclasses import replace

    from eval.dagger import DaggerConfig
    from eval.delay_stage import first_rounds

    push_given = tuple(getattr(args, name) for name in dagger_cli.PUSH_OPTIONS)
    dagger_only = (
        args.rounds,
        args.teacher,
        *push_given,
        args.dagger_obs_noise,
        *(getattr(args, name) for name in dagger_cli.CONSOLIDATE_OPTIONS),
    )
    if not args.dagger:
        if any(v is not None for v in dagger_only) or args.delay_stage:
            raise ConfigError(
                "seed-study: --rounds, --push-rounds/-perturb/-speeds/-steps, --dagger-obs-noise, "
                "--consolidate(-noise/-labels), --delay-stage and --teacher apply only with --dagger"
            )
        return None
    defaults = first_rounds() if args.delay_stage else DaggerConfig()
    rounds = defaults.rounds if args.rounds is None else args.rounds
    push = dagger_cli.push_rounds(defaults.push, args)
    noise = defaults.train.obs_noise if args.dagger_obs_noise is None else args.dagger_obs_noise
    rounds_train = replace(defaults.train, obs_noise=noise)
    consolidate = defaults.consolidate
    if any(getattr(args, name) is not None for name in dagger_cli.CONSOLIDATE_OPTIONS):
        consolidate = dagger_cli.consolidation(args, rounds_train.lr)
    return replace(defaults, rounds=rounds, push=push, train=rounds_train, consolidate=consolidate)


def _seed_study(args) -> int:
    from eval.delay_stage import DelayStage
    from eval.evaluate import TERRAIN_SETS, EvalConfig, sweeps_for
    from eval.known_seed import parse_known
    from eval.seed_study import parse_seeds, seed_study

    seeds = parse_seeds(args.seeds)
    known = tuple(parse_known(text) for text in args.known or ())
    config = _train_config(args)
    evaluation = EvalConfig(
        terrains=TERRAIN_SETS.get(args.terrains) or specs(args.terrains),
        speeds=floats(args.speeds),
        episodes=args.episodes,
        duration=args.duration,
        seed=args.eval_seed,
    )
    backend = backend_of(args)
    model = network_config(args)
    dagger_cfg = study_dagger_config(args)
    teacher = dagger_cli.labelling_teacher(args.teacher or "rl") if args.dagger else None
    if not Path(args.data).is_file():
        raise ConfigError(f"--data {args.data}: no such file")
    sweeps = sweeps_for(args.terrains, args.sweep)
    record = seed_study(
        args.data, args.out, seeds, config, evaluation, args.kind, model, backend, not args.json, dagger_cfg, teacher,
        sweeps, known, DelayStage() if args.delay_stage else None,
    )  # fmt: skip
    if args.json:
        print(json_text({k: record[k] for k in ("seeds", "cells", "sweeps", "backend")}, indent=2))
    else:
        print((Path(args.out) / "seeds.md").read_text())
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

    _register_seed_study(sub)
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


def _register_seed_study(sub: argparse._SubParsersAction) -> None:
    from diffusion.config import DiffusionConfig
    from diffusion.config import TrainConfig as DiffusionTrainConfig

    defaults, net = DiffusionTrainConfig(), DiffusionConfig()
    from eval.evaluate import EvalConfig

    ev = EvalConfig()
    p = sub.add_parser("seed-study", help="train under several seeds, evaluate each, min / mean per cell over seeds")
    p.add_argument("--data", required=True, help="the demo dataset (.h5)")
    p.add_argument("--seeds", default="0,1,2", help="training seeds, comma-separated")
    p.add_argument("--kind", choices=["diffusion", "bc"], default="diffusion", help="the policy to train")
    p.add_argument("--epochs", type=int, default=defaults.epochs, help="passes over the training split")
    p.add_argument("--batch", type=int, default=defaults.batch_size, help="samples per step")
    p.add_argument("--lr", type=float, default=defaults.lr, help="Adam learning rate")
    p.add_argument("--ema", type=float, default=defaults.ema_decay, help="EMA decay, 0 = off")
    p.add_argument("--obs-noise", type=float, default=defaults.obs_noise, help="training observation noise scale")
    p.add_argument("--horizon", type=int, default=net.horizon, help="actions per sample, an action chunk")
    p.add_argument("--execute", type=int, default=net.execute, help="actions of a chunk executed before resampling")
    add_network_option(p)
    p.add_argument("--device", default=defaults.device, help="auto (CUDA when present), cpu or cuda")
    p.add_argument("--precision", choices=["fp32", "bf16"], default=defaults.precision, help="fp32 or bf16 autocast")
    p.add_argument(
        "--terrains", default="paper", help="a terrain set (paper, training) or specs; paper adds the slope sweep"
    )
    p.add_argument("--sweep", action="append", help="find the hardest value survived, e.g. slope:deg=12..24:2")
    p.add_argument("--speeds", default=",".join(f"{v:g}" for v in ev.speeds), help="m/s")
    p.add_argument("--episodes", type=int, default=10, help="per cell and seed")
    p.add_argument("--duration", type=float, default=ev.duration, help="s per episode")
    p.add_argument("--eval-seed", type=int, default=ev.seed, help="the first episode seed of every cell")
    p.add_argument(
        "--dagger",
        action="store_true",
        help="the robustness recipe: each seed's student then goes through DAgger (birodiff dagger's defaults, "
        "the same seed); both stages are evaluated",
    )
    p.add_argument("--teacher", help="with --dagger: the labelling teacher, rl[:CKPT] (default rl: the shipped one)")
    p.add_argument("--rounds", type=int, help="with --dagger: DAgger rounds (birodiff dagger's, 3)")
    dagger_cli.add_push_options(p, "with --dagger: ")
    p.add_argument(
        "--dagger-obs-noise",
        type=float,
        help="with --dagger: the rounds' fine-tune observation noise (birodiff dagger's --obs-noise, 0; "
        "1 with --delay-stage)",
    )
    dagger_cli.add_consolidation_options(p, "with --dagger: ")
    p.add_argument(
        "--delay-stage",
        action="store_true",
        help="with --dagger: rounds fine-tuned with noisy observations and no consolidation, then the delay "
        "stage (delayed-start rounds, 60 epochs on their aggregate: the retired diffusion_dagger_delay's "
        "recipe), evaluated as a third stage",
    )
    p.add_argument(
        "--known",
        action="append",
        metavar="SEED:RESULTS.json:student=NAME[,dagger=NAME[,delay=NAME]]",
        help="a seed trained and evaluated elsewhere under this protocol (e.g. the shipped checkpoints in make "
        "table's results): its stages' cells are read from that eval results.json into the table, not run again",
    )
    add_backend(p, 1, "trainings, the seeds' DAgger rounds, then evaluation cells, in parallel processes")
    p.add_argument("--out", required=True, help="study folder (seed_<s>/, eval/, seeds.json, seeds.md)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_seed_study)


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
    net = DiffusionConfig()
    p.add_argument("--horizon", type=int, default=net.horizon, help="actions per sample, an action chunk")
    p.add_argument("--execute", type=int, default=net.execute, help="actions of a chunk executed before resampling")
    add_network_option(p)
    p.add_argument(
        "--obs-noise",
        type=float,
        default=defaults.obs_noise,
        help="noisy observations with clean labels: noise scale as the env's obs_noise (%(default)s = off)",
    )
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
