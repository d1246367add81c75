"""Where a result comes from: the package version, the git commit, a UTC time stamp."""

from __future__ import annotations

import datetime as _dt
import os
import re
import subprocess

__all__ = ["git_commit", "package_version", "utc_timestamp"]

#: A full git commit id.
COMMIT_PATTERN = re.compile(r"^[0-9a-f]{40}$")


def git_commit(path: str | None = None) -> str | None:
    """The current git commit of the repository holding ``path`` (default: this file), or None."""
    cwd = os.path.dirname(os.path.abspath(path or __file__))
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and COMMIT_PATTERN.match(sha) else None


def package_version() -> str:
    """The installed fpic-jax version, or ``"unknown"``."""
    try:
        from importlib.metadata import version

        return version("fpic-jax")
    except Exception:  # pragma: no cover - not installed
        return "unknown"


def utc_timestamp() -> str:
    """Now, as ``YYYY-MM-DDTHH:MM:SSZ``."""
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
