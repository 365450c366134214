"""``birodiff``: one command, a subcommand per job. It parses arguments and calls library code.

One module per group of subcommands, each registering its own (``register(sub)``): model and
terrain, data, teachers, training, evaluation, interop (ONNX, LeRobot), bench. A user's mistake (a ``ConfigError`` or a
``DatasetError``) ends in one line on stderr and exit code 2; ``--debug`` shows the traceback.
Ctrl-C ends with one line. Run as the program, it then ends by SIGINT after the interpreter's
normal shutdown, as Python ends on an unhandled Ctrl-C: the shell's status is 130 and a calling
script stops too (a shell goes on after a child that handled SIGINT and exited on its own). Called
from Python, ``main`` returns 130.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from types import TracebackType

from biro_model.data.io import DatasetError
from biro_model.errors import ConfigError
from biro_model.provenance import code_revision, package_version
from eval.cli import bench, data, evaluation, interop, model, teachers, training

GROUPS = (model, data, teachers, training, evaluation, interop, bench)
# What an interrupted job kept, and how it goes on (every job writes its artefacts atomically).
RESUME = {
    "train": "checkpoints up to the last save are kept: the same command with --continue goes on from there",
    "rl-train": "checkpoints up to the last save are kept: continue with --resume OUT/latest.pt",
    "dagger": "finished stages are kept: the same command continues after them",
    "rl-demos": "finished cells are kept in OUT's partial file: the same command with --resume continues",
    "mpc-demos": "finished cells are kept in OUT's partial file: the same command with --resume continues",
    "eval": "finished cells are kept in OUT/cells.jsonl: the same command with --resume continues",
    "robustness": "finished cells are kept in OUT/cells.jsonl: the same command with --resume continues",
    "mpc-tune": "finished generations are in OUT/trials.jsonl and OUT/best.json",
}


class _Version(argparse.Action):
    """``--version``: reads the revision only when asked (git calls)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"birodiff {package_version()} (code {code_revision()})")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="birodiff", description="BiRoDiff: diffusion policies for bipedal walking")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    parser.add_argument("--version", action=_Version, nargs=0, help="print the version and code revision")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.register(sub)
    for command in sub.choices.values():
        _document(command)
    return parser


# The help of the options every job shares, where a subcommand gives none of its own.
COMMON_HELP = {
    "json": "print the summary as JSON on stdout (progress bars off)",
    "seed": "random seed: the same seed gives the same result",
    "overwrite": "replace an existing output",
}


def _document(command: argparse.ArgumentParser) -> None:
    """Every option has a help line, and a help line shows the option's default."""
    for action in command._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        action.help = action.help or COMMON_HELP.get(action.dest)
        default = action.default
        meaningful = not (default is None or default is False or default is argparse.SUPPRESS or default == "")
        if action.help and meaningful and "%(default)" not in action.help:
            action.help += " (default: %(default)s)"


def _quiet_on_interrupt(kind: type[BaseException], error: BaseException, traceback: TracebackType | None) -> None:
    """The interpreter's last hook after an interrupt already reported in one line: no traceback."""
    if not issubclass(kind, KeyboardInterrupt):
        sys.__excepthook__(kind, error, traceback)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for the options given (``given_options``)
    try:
        return args.run(args)
    except (ConfigError, DatasetError) as error:
        if args.debug:
            raise
        print(f"birodiff {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.debug:
            raise
        if argv is None:  # run as the program: a second Ctrl-C during shutdown is not a traceback
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        hint = RESUME.get(args.command, "nothing half-written was left in place")
        print(f"birodiff {args.command}: interrupted; {hint}", file=sys.stderr)
        if argv is not None:  # called from Python: the caller's signal handling is its own
            return 130
        # The interrupt leaves main quietly, so Python ends by SIGINT after its normal shutdown.
        # (Python 3.11 ends so anyway once an interrupt has passed through a string exec, as in
        # dataclasses and lazy imports: returning 130 gave exit 130 or SIGINT by where it landed.)
        sys.excepthook = _quiet_on_interrupt
        raise
    except BrokenPipeError:  # the output was piped into a reader that stopped (head)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
