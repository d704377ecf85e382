"""What a results file records about where it came from."""

from __future__ import annotations

import subprocess


def git_commit() -> str:
    """The short commit hash of the working tree, or "unknown" outside a git checkout."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
