"""The log lines of long jobs (a DAgger round done, a seed's stage finished): on stderr and flushed,
beside the progress bars, so that a command's stdout carries its result alone (with ``--json``, one
JSON document a script can parse) and a job run in the background shows its progress in its log."""

from __future__ import annotations

import sys


def log_line(*parts) -> None:
    print(*parts, file=sys.stderr, flush=True)
