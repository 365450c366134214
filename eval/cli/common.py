"""Parsers shared by the subcommands: numbers, terrain specs, SPEC@VALUE items, --net, the
training options train and seed-study share, and which options a command line gave."""

from __future__ import annotations

import argparse

from biro_model.errors import ConfigError


def floats(text: str, option: str = "") -> tuple[float, ...]:
    """'0.3,1' -> (0.3, 1.0); a bad value is a ConfigError naming ``option`` (e.g. '--speeds') when given."""
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError as error:
        raise ConfigError(
            f"{option + ': ' if option else ''}expected comma-separated numbers, found {text!r}"
        ) from error


def specs(text: str) -> tuple[str, ...]:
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


def spec_values(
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


def given_options(args: argparse.Namespace) -> set[str]:
    """The destinations of the options given on ``args``' command line, told from those left at their
    defaults: the same command line parsed again with every default suppressed."""
    from eval.cli import build_parser

    def suppress(parser: argparse.ArgumentParser) -> None:
        parser._defaults.clear()  # set_defaults' (the job to run)
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for command in action.choices.values():
                    suppress(command)
            action.default = argparse.SUPPRESS

    parser = build_parser()
    suppress(parser)
    return set(vars(parser.parse_args(args.argv)))


def fresh_output(path, overwrite: bool, allowed: str = "--overwrite") -> None:
    """Refuse an existing non-empty output folder (or an existing file) unless ``overwrite``."""
    from pathlib import Path

    path = Path(path)
    if overwrite or not path.exists():
        return
    if path.is_dir() and not any(path.iterdir()):
        return
    raise ConfigError(f"{path}: exists and is not empty (pass {allowed} to write into it)")


def add_backend(parser, workers_default: int, workers_help: str) -> None:
    """``--workers N`` and ``--ray [ADDRESS]``: where a job's independent tasks run."""
    parser.add_argument("--workers", type=int, default=workers_default, help=workers_help)
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run the tasks on Ray: a local instance of --workers CPUs, or the cluster at ADDRESS",
    )


def backend_of(args):
    """The Backend the options name; Ray checked to be installed before any work."""
    import os

    from biro_model.parallel import Backend, check_ray

    if args.ray:
        check_ray()
    return Backend(workers=args.workers or os.cpu_count() or 1, ray=args.ray)


def add_noise_labels_option(p: argparse.ArgumentParser) -> None:
    """``--noise-labels clean|teacher``: how train and seed-study label their noisy observations (one
    teacher labels them; the per-sample ``labeller`` is the DAgger consolidation's, of two teachers)."""
    from diffusion.config import TrainConfig

    p.add_argument(
        "--noise-labels",
        choices=("clean", "teacher"),
        default=TrainConfig().noise_labels,
        help="labels of the noisy observations: the recorded ones (clean), or those plus the RL teacher's "
        "response to the noise (teacher; needs --obs-noise > 0; for a chunk, its first action) (%(default)s)",
    )


def add_network_option(p: argparse.ArgumentParser, purpose: str = "network sizes over the paper's (a new run)") -> None:
    """``--net KEY=VALUE,...``: the train, seed-study and bench sampler option (parse_network)."""
    from diffusion.config import NETWORK_SIZES

    keys = ", ".join(NETWORK_SIZES)
    p.add_argument(
        "--net",
        default="",
        metavar="KEY=VALUE,...",
        help=f"{purpose}, e.g. latent_dim=128,denoiser_hidden=512 (keys: {keys})",
    )


def train_config(args, **fields):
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
        split_seed=args.split_seed,
        **fields,
    )


def add_split_seed_option(p) -> None:
    """--split-seed, for train and the seed study: one train/validation split for every seed."""
    p.add_argument(
        "--split-seed",
        type=int,
        help="seed of the train/validation split of episodes (default: --seed); one split for several seeds "
        "makes their validation losses comparable",
    )


def network_config(args):
    """The network of a new run: --horizon/--execute and the --net sizes over the paper's."""
    from diffusion.config import DiffusionConfig, parse_network

    return DiffusionConfig(horizon=args.horizon, execute=args.execute, **parse_network(args.net))
