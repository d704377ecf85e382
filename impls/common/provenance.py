"""What a results file records about where it came from."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

#: the repository's root (the folder above ``impls/``)
REPO = Path(__file__).resolve().parents[2]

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


def machine() -> dict:
    """The CPU a result was measured on: its model name, logical cores and widest matrix/vector units
    (``amx`` > ``avx512`` > ``avx2`` > ``other``), read from /proc/cpuinfo (Linux; elsewhere the
    platform's processor string). Rates from machines with different units do not compare."""
    model, flags = None, set()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:                      # the first processor's entries are enough
                key, _, value = (part.strip() for part in line.partition(":"))
                if key == "model name" and model is None:
                    model = value
                elif key == "flags":
                    flags = set(value.split())
                    break
    except OSError:
        pass
    model = model or platform.processor() or "unknown"
    units = ("amx" if "amx_tile" in flags else "avx512" if "avx512f" in flags else "avx2" if "avx2" in flags
             else "other")
    return {"cpu": model, "logical_cores": os.cpu_count(), "units": units}


def machine_line(m: dict | None) -> str:
    """'AMD EPYC 7B13 (2 logical cores, avx2)' for a report ("not recorded" for older files)."""
    if not m:
        return "not recorded"
    return f"{m.get('cpu', 'unknown CPU')} ({m.get('logical_cores', '?')} logical cores, {m.get('units', '?')})"


def versions_line(versions: dict[str, str] | None) -> str:
    """'python 3.11.7, hypothesis 6.173.2, ...' for a report ("not recorded" for older files)."""
    if not versions:
        return "not recorded"
    return ", ".join(f"{name} {version}" for name, version in versions.items())


def portable(text: str) -> str:
    """``text`` with this checkout's and this user's paths written as the repository-relative path and
    ``~`` (a report must not depend on where the repository or the home directory lie)."""
    return text.replace(str(REPO) + "/", "").replace(str(Path.home()), "~")
