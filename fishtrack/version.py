"""The package's version, and the git commit when it runs from a checkout.

Both go into every ``summary.json`` and ``track.json``, so that a result can be traced
to the code that made it. Every change that moves tracked points or summary figures
bumps `__version__`.
"""
from __future__ import annotations

import functools
import subprocess
from pathlib import Path

__version__ = "0.7.0"

_PACKAGE_DIR = Path(__file__).resolve().parent


@functools.cache
def git_commit() -> str | None:
    """The commit of the checkout this package is imported from (``+dirty`` if edited), else None.

    Only a checkout whose top level holds this package counts: an installed copy inside
    some other repository's tree (a venv in a project folder) has no commit of its own.
    """
    root = _PACKAGE_DIR.parent
    if not (root / ".git").exists():
        return None
    try:
        def git(*args: str) -> str:
            return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                                  timeout=5, check=True).stdout.strip()

        if Path(git("rev-parse", "--show-toplevel")).resolve() != root:
            return None
        commit = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", _PACKAGE_DIR.name)
    except (OSError, subprocess.SubprocessError):  # no git, or not a repository after all
        return None
    return commit + ("+dirty" if dirty else "")


def provenance() -> dict:
    """``{"fishtrack_version": ..., "fishtrack_commit": ...}`` for the files a run writes."""
    return {"fishtrack_version": __version__, "fishtrack_commit": git_commit()}
