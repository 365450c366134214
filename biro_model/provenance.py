"""Where an artefact came from: the version and the git revision of the code that made it."""

from __future__ import annotations

import hashlib
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parent.parent  # the folder holding the packages


def code_revision() -> str:
    """The commit of the source tree these packages were imported from (not the working
    directory's repository), with ``-dirty`` when tracked files differ from it; ``unknown`` when the
    packages do not sit in a git work tree (an installed wheel)."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(SOURCE_ROOT), *args], capture_output=True, text=True, check=True
        ).stdout.strip()

    try:
        top = Path(git("rev-parse", "--show-toplevel")).resolve()
        if top != SOURCE_ROOT:  # the packages are inside some other repository (a venv in a checkout)
            return "unknown"
        dirty = git("status", "--porcelain", "--untracked-files=no")
        return git("rev-parse", "HEAD") + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def package_version() -> str:
    try:
        return version("birodiff")
    except PackageNotFoundError:
        return "unknown"


def file_fingerprint(path: str | Path, limit: int = 64 << 20) -> str:
    """sha256 of the first 64 MiB and the size: identifies a dataset or a checkpoint cheaply,
    wherever the file lies."""
    path = Path(path)
    digest = hashlib.sha256()
    with path.open("rb") as f:
        digest.update(f.read(limit))
    return f"{digest.hexdigest()[:16]}-{path.stat().st_size}"
