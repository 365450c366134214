"""DAgger: the rounds (``birodiff dagger``) and the labelling teacher they and the seed study name."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from biro_model.atomic import json_text
from biro_model.errors import ConfigError
from eval.cli.common import floats, specs

if TYPE_CHECKING:
    from diffusion.config import TrainConfig
    from eval.dagger import DaggerConfig, PushRounds


def labelling_teacher(spec: str, option: str = "--teacher") -> str:
    """--teacher rl[:CKPT] -> the checkpoint that labels DAgger's states (rl: the shipped one; rl_push:
    the shipped push-recovery teacher)."""
    from biro_model.shipped import shipped_checkpoint
    from eval.controllers import checkpoint_kind

    kind, _, path = spec.partition(":")
    if kind not in ("rl", "rl_push"):
        raise ConfigError(
            f"{option} {spec!r}: only the RL teacher (rl[:CKPT], rl_push) labels states it did not produce "
            "(the MPC teacher's action depends on the gait state of the episode it walked itself)"
        )
    if path and not Path(path).is_file():
        raise ConfigError(f"{option} {spec!r}: {path}: no such file")
    found = checkpoint_kind(path) if path else "rl"
    if found != "rl":
        raise ConfigError(f"{option} {spec!r}: {path}: a {found} checkpoint, expected rl")
    return path or str(shipped_checkpoint(kind))


def dagger_config(args) -> DaggerConfig:
    """`birodiff dagger`'s options as a DaggerConfig."""
    from dataclasses import replace

    from eval.dagger import DaggerConfig

    defaults = DaggerConfig()
    push = push_rounds(defaults.push, args)
    rounds_train = replace(defaults.train, epochs=args.epochs, lr=args.lr, obs_noise=args.obs_noise, lr_warmup_steps=10)
    return DaggerConfig(
        rounds=args.rounds,
        beta0=args.beta0,
        beta_decay=args.beta_decay,
        terrains=specs(args.terrains),
        speeds=floats(args.speeds),
        steps_per_cell=args.steps,
        episode_s=args.episode_s,
        num_envs=args.envs,
        perturb=args.perturb,
        train=rounds_train,
        seed=args.seed,
        push=push,
        student_options=args.student_options,
        consolidate=consolidation(args, rounds_train.lr),
        consolidate_seed=args.consolidate_seed,
    )


def _recipe_consolidation() -> TrainConfig:
    """The consolidation of `birodiff dagger`'s recipe (``DaggerConfig().consolidate``)."""
    from eval.dagger import DaggerConfig

    recipe = DaggerConfig().consolidate
    assert recipe is not None
    return recipe


CONSOLIDATE_OPTIONS = ("consolidate", "consolidate_noise", "consolidate_labels")  # None: the recipe's


def consolidation(args, lr: float) -> TrainConfig | None:
    """--consolidate EPOCHS --consolidate-noise X --consolidate-labels L: `birodiff train --init`'s
    settings with these epochs, the rounds' learning rate ``lr``, this observation noise and its
    labels; the recipe's (``DaggerConfig``'s) for each one not given, None for ``--consolidate 0`` (no
    consolidation); checked before any work."""
    from dataclasses import replace

    recipe = _recipe_consolidation()
    epochs, noise, labels = (getattr(args, name) for name in CONSOLIDATE_OPTIONS)
    if (noise is not None or labels is not None) and epochs == 0:
        raise ConfigError("--consolidate-noise/-labels apply to a consolidation: --consolidate 0 has none")
    if (epochs is not None and epochs < 0) or (noise is not None and noise < 0):
        raise ConfigError(f"--consolidate {epochs} --consolidate-noise {noise}: expected both >= 0")
    if epochs == 0:
        return None
    noise = recipe.obs_noise if noise is None else noise
    if labels is None:  # without noise there is nothing for the teacher to label
        labels = recipe.noise_labels if noise > 0 else "clean"
    if labels != "clean" and noise <= 0:
        raise ConfigError(f"--consolidate-labels {labels}: labels noisy observations; --consolidate-noise is 0")
    return replace(
        recipe,
        epochs=recipe.epochs if epochs is None else epochs,
        lr=lr,
        obs_noise=noise,
        noise_labels=labels,
    )


NOT_FROM_RUN = ("out", "start_from", "json")  # the options of `birodiff dagger` --from does not take from RUN


def run_options(run: dict) -> dict:
    """A run's recorded settings (dagger.json's ``settings``) as `birodiff dagger`'s options, by
    destination, that give them (``dagger_config``'s inverse; its file paths as recorded): every
    option but ``NOT_FROM_RUN``. Older runs' missing settings are those they ran with."""

    def joined(values: list[float]) -> str:
        return ",".join(f"{v:g}" for v in values)

    train, push, consolidate = run["train"], run.get("push"), run.get("consolidate")
    return {
        "student": run["student"],
        "teacher": run["teacher"],
        "demos": run["demos"],
        "rounds": run["rounds"],
        "beta0": run["beta0"],
        "beta_decay": run["beta_decay"],
        "terrains": ",".join(run["terrains"]),
        "speeds": joined(run["speeds"]),
        "steps": run["steps_per_cell"],
        "episode_s": run["episode_s"],
        "envs": run["num_envs"],
        "perturb": run["perturb"],
        "epochs": train["epochs"],
        "lr": train["lr"],
        "obs_noise": train["obs_noise"],
        "student_options": run.get("student_options", ""),
        "seed": run["seed"],
        "consolidate": 0 if consolidate is None else consolidate["epochs"],
        "consolidate_noise": None if consolidate is None else consolidate["obs_noise"],
        "consolidate_labels": None if consolidate is None else consolidate["noise_labels"],
        "consolidate_seed": run.get("consolidate_seed"),
        # No push settings: no push round; a push teacher of None: the run's teacher labelled them.
        "push_rounds": 0 if push is None else push["rounds"],
        "push_perturb": None if push is None else push["perturb"],
        "push_speeds": None if push is None else joined(push["speeds"]),
        "push_steps": None if push is None else push["steps_per_cell"],
        "push_teacher": (push or {}).get("teacher") or run["teacher"],
    }


def with_run_options(args) -> None:
    """--from RUN: every option not given on the command line set to RUN's (``run_options``); its
    files found from here (a shipped checkpoint in this install's), or a one-line error naming the
    option to give instead. The consolidation's labels follow a given --consolidate-noise, and
    --consolidate 0 takes none of RUN's consolidation."""
    import json

    from biro_model.shipped import recorded_file
    from eval.cli.common import given_options

    path = Path(args.start_from) / "dagger.json"
    if not path.is_file():
        raise ConfigError(f"--from {args.start_from}: not a DAgger run folder (no dagger.json)")

    def found(option: str, recorded: str) -> str:
        file = recorded_file(recorded)
        flag = "--" + option.replace("_", "-")
        if not file.is_file():
            raise ConfigError(f"{path}: its {flag[2:]} {recorded} is not found from here; give {flag}")
        return f"rl:{file}" if option in ("teacher", "push_teacher") else str(file)

    given = given_options(args)
    if "consolidate" in given and args.consolidate == 0:
        given.update(CONSOLIDATE_OPTIONS, {"consolidate_seed"})  # none: nothing of RUN's consolidation
    elif "consolidate_noise" in given:
        given.add("consolidate_labels")  # the labels of the noise given (``consolidation``)
    try:
        recorded = run_options(json.loads(path.read_text())["settings"])
    except (ValueError, KeyError, TypeError) as error:  # not JSON, or not a run's record
        raise ConfigError(f"{path}: not a DAgger run's record (expected its settings; {error!r})") from error
    for option, value in recorded.items():
        if option in given:
            continue
        if option == "demos":
            value = [found(option, demo) for demo in value]
        elif option in ("student", "teacher", "push_teacher"):
            value = found(option, value)
        setattr(args, option, value)


def _dagger(args) -> int:
    from eval.controllers import DEFAULTS
    from eval.dagger import dagger

    if args.start_from is not None:
        with_run_options(args)
    elif not args.demos:
        raise ConfigError("--demos: the student's demo dataset(s) are required (or --from RUN, which takes RUN's)")
    teacher = labelling_teacher(args.teacher)
    config = dagger_config(args)
    if args.consolidate_seed is not None and config.consolidate is None:
        raise ConfigError("--consolidate-seed seeds a consolidation: --consolidate 0 has none")
    summary = dagger(
        args.student or str(DEFAULTS["diffusion"]),
        teacher,
        args.demos,
        args.out,
        config,
        progress=not args.json,  # the rounds' log lines on stderr either way
        start_from=args.start_from,
    )
    if args.json:
        print(json_text(summary, indent=2))
    else:
        print(f"done: {summary['out_dir']}; final student {summary['student']}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from eval.dagger import DaggerConfig

    dg = DaggerConfig()
    p = sub.add_parser("dagger", help="DAgger rounds: the student walks, the RL teacher labels, the student fine-tunes")
    p.add_argument("--student", help="diffusion checkpoint to start from (default: the shipped merged-data policy)")
    p.add_argument("--teacher", default="rl", help="the labelling teacher, rl[:CKPT] (rl: the shipped one)")
    p.add_argument(
        "--demos", nargs="+", help="the student's original demo dataset(s), aggregated (required without --from)"
    )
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
    p.add_argument(
        "--obs-noise",
        type=float,
        default=dg.train.obs_noise,
        help="the rounds' fine-tune observation noise, as the env's obs_noise (default %(default)g: clean; the "
        "consolidation adds its own)",
    )
    add_push_options(p)
    p.add_argument(
        "--student-options",
        default=dg.student_options,
        help="controller options the student acts with in the rounds, e.g. 'sampler=ddim&steps=10&eta=1' "
        "(default: the checkpoint's defaults, DDPM)",
    )
    add_consolidation_options(p)
    p.add_argument(
        "--consolidate-seed",
        type=int,
        metavar="S",
        help="the consolidation's training seed (default: --seed); with --from, the same rounds consolidated again",
    )
    p.add_argument("--seed", type=int, default=dg.seed)
    p.add_argument("--out", required=True, help="run folder; the same --out and options continue a killed run")
    p.add_argument(
        "--from",
        dest="start_from",
        metavar="RUN",
        help="start a new --out with the finished rounds of the run folder RUN (hard links; its consolidation "
        "left out) and RUN's options for every one not given: e.g. --consolidate-seed S alone consolidates "
        "them again with another seed",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_dagger)


PUSH_OPTIONS = ("push_rounds", "push_perturb", "push_speeds", "push_steps", "push_teacher")


def add_push_options(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """--push-rounds, --push-perturb, --push-speeds, --push-steps and --push-teacher, for `birodiff dagger`
    and the seed study; each left out is the recipe's (``PushRounds``'), see ``push_rounds``."""
    from eval.dagger import PushRounds

    recipe = PushRounds()
    speeds = ",".join(f"{v:g}" for v in recipe.speeds)
    p.add_argument(
        "--push-rounds",
        type=int,
        help=f"{prefix}rounds after --rounds walked pushed at --push-speeds, where the student still falls "
        f"(default {recipe.rounds})",
    )
    p.add_argument("--push-perturb", help=f"{prefix}the push rounds' perturbations (default {recipe.perturb})")
    p.add_argument("--push-speeds", help=f"{prefix}the push rounds' speeds, m/s (default {speeds})")
    p.add_argument(
        "--push-steps", type=int, help=f"{prefix}labels per cell and push round (default {recipe.steps_per_cell})"
    )
    p.add_argument(
        "--push-teacher",
        help=f"{prefix}the RL teacher that labels the push rounds, rl[:CKPT] (default rl_push: the shipped teacher "
        "trained pushed every 4 s, for push recovery; rl: the shipped teacher)",
    )


def push_rounds(defaults: PushRounds, args) -> PushRounds:
    """``defaults`` with each of the push options given in ``args`` in its place (checked here, before any
    work: a bad perturbation or a negative count is one line)."""
    from dataclasses import replace

    speeds = None if args.push_speeds is None else floats(args.push_speeds, "--push-speeds")
    given = {
        "rounds": args.push_rounds,
        "perturb": args.push_perturb,
        "speeds": speeds,
        "steps_per_cell": args.push_steps,
        "teacher": None if args.push_teacher is None else labelling_teacher(args.push_teacher, "--push-teacher"),
    }
    return replace(defaults, **{k: v for k, v in given.items() if v is not None})


def add_consolidation_options(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """--consolidate EPOCHS, --consolidate-noise and --consolidate-labels, for `birodiff dagger` and the
    seed study."""
    from diffusion.config import NOISE_LABELS

    recipe = _recipe_consolidation()
    p.add_argument(
        "--consolidate",
        type=int,
        default=None,
        metavar="EPOCHS",
        help=f"{prefix}after the last round, train its student on for EPOCHS more on the last aggregate, the "
        f"final student (default {recipe.epochs}; 0: none, the last round's student is the final one)",
    )
    p.add_argument(
        "--consolidate-noise",
        type=float,
        default=None,
        help=f"{prefix}the consolidation's observation noise, as the env's obs_noise (default {recipe.obs_noise:g})",
    )
    p.add_argument(
        "--consolidate-labels",
        choices=NOISE_LABELS,
        default=None,
        help=f"{prefix}what the consolidation's noisy observations are labelled with: their recorded labels "
        "(clean), or those plus the RL teacher's response to the noise (teacher: on the teacher's own labels, "
        "what it does on the noisy observation), or plus the response of the teacher that gave each label "
        f"(labeller: the push teacher's on the push rounds' labels) (default {recipe.noise_labels})",
    )
