"""Where the shipped checkpoints are, in a checkout and in an installed wheel: one definition.

Looked up in this order: ``$BIRODIFF_CHECKPOINTS`` when set; ``checkpoints/`` of the source tree
(the repository beside the packages); the package data of an installed wheel
(``biro_model.shipped_checkpoints``, the same folder packaged by pyproject.toml).
"""

from __future__ import annotations

import os
from pathlib import Path


def shipped_dir() -> Path:
    """The folder holding ``rl/``, ``diffusion_merged/``, ... each with policy.pt and manifest.json."""
    override = os.environ.get("BIRODIFF_CHECKPOINTS")
    if override:
        return Path(override)
    source = Path(__file__).resolve().parent.parent / "checkpoints"
    if source.is_dir():
        return source
    return Path(__file__).resolve().parent / "shipped_checkpoints"  # where the wheel installs them


def shipped_checkpoint(name: str) -> Path:
    """``shipped_checkpoint("rl")`` -> .../rl/policy.pt."""
    return shipped_dir() / name / "policy.pt"


def portable_path(path: str | Path) -> str:
    """A path as an artefact records it, never one machine's absolute path: a shipped checkpoint
    as ``checkpoints/<name>/<file>`` (wherever the checkpoints are installed), a path inside the
    working directory relative to it, anything else by its file name."""
    path = Path(path).resolve()
    try:
        return str(Path("checkpoints") / path.relative_to(shipped_dir().resolve()))
    except ValueError:
        pass
    if len(path.parts) >= 3 and path.parts[-3] in ("checkpoints", "shipped_checkpoints"):
        return str(Path("checkpoints", *path.parts[-2:]))  # a shipped checkpoint of another install
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return path.name


def recorded_file(recorded: str) -> Path:
    """A path as ``portable_path`` recorded it, found from here: ``checkpoints/<name>/<file>`` in this
    install's shipped checkpoints, any other relative to the working directory."""
    parts = Path(recorded).parts
    if parts[:1] == ("checkpoints",):
        return shipped_dir().joinpath(*parts[1:])
    return Path(recorded)


def portable_record(value):
    """A copy of a JSON-like record with every absolute path in it made portable (``portable_path``):
    what a shipped artefact keeps of the metadata it was made from."""
    if isinstance(value, dict):
        return {k: portable_record(v) for k, v in value.items()}
    if isinstance(value, list):
        return [portable_record(v) for v in value]
    if isinstance(value, str) and value.startswith("/") and " " not in value:
        return portable_path(value)
    return value
