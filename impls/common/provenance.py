"""What a results file records about where it came from."""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess

#: the packages whose versions every results file records (nox installs them from constraints.txt)
VERSIONED_PACKAGES = ("hypothesis", "numpy", "scipy", "jax", "jaxlib", "torch", "pytest")


def git_commit() -> str:
    """The short commit hash of the working tree, or "unknown" outside a git checkout."""
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def package_versions() -> dict[str, str]:
    """{"python": ..., package: version or "not installed"}, read without importing the packages."""
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def versions_line(versions: dict[str, str] | None) -> str:
    """'python 3.11.7, hypothesis 6.173.2, ...' for a report ("not recorded" for older files)."""
    if not versions:
        return "not recorded"
    return ", ".join(f"{name} {version}" for name, version in versions.items())
