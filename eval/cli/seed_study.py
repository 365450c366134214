"""``birodiff seed-study``: one training recipe under several seeds, each evaluated on the same
cells (``eval/seed_study.py``), optionally through the DAgger recipe."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from biro_model.atomic import json_text
from biro_model.errors import ConfigError
from eval.cli import dagger as dagger_cli
from eval.cli.common import (
    add_backend,
    add_network_option,
    add_noise_labels_option,
    add_split_seed_option,
    backend_of,
    floats,
    network_config,
    specs,
    train_config,
)

if TYPE_CHECKING:
    from eval.dagger import DaggerConfig


def study_dagger_config(args) -> DaggerConfig | None:
    """seed-study's --dagger options as the DaggerConfig each seed's rounds follow (None without
    --dagger): `birodiff dagger`'s recipe, or with --delay-stage the rounds that stage starts from."""
    from dataclasses import replace

    from eval.dagger import DaggerConfig
    from eval.delay_stage import first_rounds

    push_given = tuple(getattr(args, name) for name in dagger_cli.PUSH_OPTIONS)
    dagger_only = (
        args.rounds,
        None if args.noise_labels == "teacher" else args.teacher,  # it labels the trainings' noise too
        *push_given,
        args.dagger_obs_noise,
        *(getattr(args, name) for name in dagger_cli.CONSOLIDATE_OPTIONS),
    )
    if not args.dagger:
        if any(v is not None for v in dagger_only) or args.delay_stage:
            raise ConfigError(
                "seed-study: --rounds, --push-rounds/-perturb/-speeds/-steps/-teacher, --dagger-obs-noise, "
                "--consolidate(-noise/-labels), --delay-stage and --teacher apply only with --dagger (--teacher "
                "also with --noise-labels teacher)"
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
    config = train_config(args, noise_labels=args.noise_labels)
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
    from diffusion.objective import check_noise_labels

    check_noise_labels(config, args.noise_labels == "teacher")
    labels_teacher = args.dagger or args.noise_labels == "teacher"
    teacher = dagger_cli.labelling_teacher(args.teacher or "rl") if labels_teacher else None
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


def register(sub: argparse._SubParsersAction) -> None:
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
    add_split_seed_option(p)
    p.add_argument("--obs-noise", type=float, default=defaults.obs_noise, help="training observation noise scale")
    add_noise_labels_option(p)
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
    p.add_argument(
        "--teacher",
        help="with --dagger or --noise-labels teacher: the labelling teacher, rl[:CKPT] (default rl: the shipped one)",
    )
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
