"""Where an artefact came from: the git revision of the code that made it."""

from __future__ import annotations

import subprocess


def code_revision() -> str:
    """``HEAD``'s commit, with ``-dirty`` when the work tree has uncommitted changes; ``unknown`` outside git."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
