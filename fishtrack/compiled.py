"""numba's `njit` with its on-disk cache outside the installed package.

numba's default cache is a ``__pycache__`` beside the source, inside the installed
package: pip does not know those files, so an upgrade or a switch to an editable install
leaves the directory behind (and Python then imports it as a namespace package), and a
read-only shared install cannot cache at all. Every compiled kernel of fishtrack
(`fishtrack.points._kernels`, `fishtrack.video._jpeg_kernels`) is decorated with
`cached_njit` instead. This module imports nothing from fishtrack.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from numba import njit
from numba.core import config as numba_config


def kernel_cache_dir() -> Path:
    """Where compiled kernels are cached: ``$NUMBA_CACHE_DIR`` when the user set it,
    else ``$XDG_CACHE_HOME/fishtrack`` (``~/.cache/fishtrack``)."""
    if numba_config.CACHE_DIR:
        return Path(numba_config.CACHE_DIR)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fishtrack"


def _writable_cache_dir() -> str:
    wanted = kernel_cache_dir()
    try:
        wanted.mkdir(parents=True, exist_ok=True)
        if os.access(wanted, os.W_OK):
            return str(wanted)
    except OSError:
        pass
    # A read-only home (some cluster nodes): cache per user in the temporary directory.
    return os.path.join(tempfile.gettempdir(), f"fishtrack-kernels-{os.getuid()}")


def cached_njit(func):
    """`njit` with numba's on-disk cache in `kernel_cache_dir`, not beside the source.

    numba picks a function's cache location when it is decorated, from
    ``numba.config.CACHE_DIR``; it is set for that moment only, so other numba code in
    the same process keeps its own choice.
    """
    saved = numba_config.CACHE_DIR
    numba_config.CACHE_DIR = _writable_cache_dir()
    try:
        return njit(cache=True, nogil=True)(func)
    finally:
        numba_config.CACHE_DIR = saved
