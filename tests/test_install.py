"""Installing, upgrading to an editable install and uninstalling leave nothing behind;
tracking works from a read-only site-packages (a shared lab install).

Real pip, real venvs, a real first run that compiles the numba kernels. The new venvs
see the test environment's dependencies through a ``.pth`` line (so nothing is
downloaded but the build backend) and get fishtrack itself installed from a copy of
this checkout. Root writes through permission bits, so as root the read-only run
happens in a private mount namespace where site-packages is mounted read-only
(``unshare -m``); where that is not allowed the check is that nothing was written.
"""
from __future__ import annotations

import os
import shutil
import site
import stat
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_videos" / "straight.avi"
READ_ONLY_MOUNT = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'


@pytest.fixture
def world(tmp_path):
    return tmp_path


def copy_source(dest: Path) -> Path:
    """The project as a user's clone holds it (no build/, no venvs, no caches)."""
    shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
        "reports", "site", "benchmarks", "docs", "tests"))
    return dest


def make_venv(path: Path) -> tuple[Path, Path]:
    """A venv whose own site-packages comes first, then this environment's (for the dependencies)."""
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    python = path / "bin" / "python"
    purelib = Path(subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    # .pth lines are appended after the venv's own directory, and .pth files inside them are
    # not run: this environment's own fishtrack (an editable finder) stays invisible.
    parents = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (purelib / "_test_dependencies.pth").write_text("\n".join(parents) + "\n")
    return python, purelib


def pip(python: Path, *args, cwd: Path):
    proc = subprocess.run([python, "-m", "pip", "--disable-pip-version-check", "-q", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]


def fishtrack_files(purelib: Path) -> list[str]:
    """Every file and folder in site-packages that belongs to fishtrack (package, metadata, editable hooks)."""
    return sorted(str(p.relative_to(purelib)) for p in purelib.rglob("*")
                  if "fishtrack" in p.relative_to(purelib).parts[0].lower())


def track(python: Path, work: Path, out: str, *, read_only: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "HOME": str(work / "home"), "XDG_CACHE_HOME": str(work / "home" / ".cache")}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("PYTHONPATH", None)
    command = [str(python), "-m", "fishtrack", "track", str(work / "clip.avi"), "--out", str(work / out),
               "--end", "29", "--quiet"]
    if read_only is not None and os.geteuid() == 0 and can_mount_read_only(work):
        command = ["unshare", "-m", "sh", "-c", READ_ONLY_MOUNT, str(read_only), *command]
    return subprocess.run(command, cwd=work, env=env, capture_output=True, text=True, timeout=600)


def can_mount_read_only(work: Path) -> bool:
    probe = work / "probe"
    probe.mkdir(exist_ok=True)
    proc = subprocess.run(["unshare", "-m", "sh", "-c", READ_ONLY_MOUNT, str(probe), "touch", str(probe / "x")],
                          capture_output=True, text=True) if shutil.which("unshare") else None
    return proc is not None and proc.returncode != 0 and "Read-only" in proc.stderr and not (probe / "x").exists()


def make_read_only(tree: Path) -> None:
    for p in [tree, *tree.rglob("*")]:
        if not p.is_symlink():
            p.chmod(stat.S_IMODE(p.stat().st_mode) & ~0o222)


def test_read_only_install_then_editable_then_uninstall_leaves_nothing(world):
    source = copy_source(world / "src")
    shutil.copy(SAMPLE, world / "clip.avi")
    (world / "home").mkdir()
    python, purelib = make_venv(world / "venv")

    pip(python, "install", "--no-deps", ".", cwd=source)
    installed = fishtrack_files(purelib)
    assert "fishtrack/__init__.py" in installed

    # a shared lab install: nobody may write into site-packages, and the first run compiles the kernels
    make_read_only(purelib)
    try:
        proc = track(python, world, "ro", read_only=purelib)
    finally:
        for p in [purelib, *purelib.rglob("*")]:
            if not p.is_symlink():
                p.chmod(stat.S_IMODE(p.stat().st_mode) | 0o200)
    assert proc.returncode == 0, proc.stderr
    assert (world / "ro" / "points.csv").is_file()
    assert fishtrack_files(purelib) == installed  # nothing written beside the package
    cache = world / "home" / ".cache" / "fishtrack"
    assert any(cache.rglob("*.nbi")), "the compiled kernels were not cached in the user's cache directory"

    # writable again, as a personal install: a run still writes nothing beside the package
    # (the 0.1.0 bug: numba's cache in site-packages/fishtrack/__pycache__, left behind by pip)
    proc = track(python, world, "rw")
    assert proc.returncode == 0, proc.stderr
    assert fishtrack_files(purelib) == installed

    # upgrade to an editable install of the same source, run again, uninstall
    pip(python, "install", "--no-deps", "-e", ".", cwd=source)
    proc = track(python, world, "editable")
    assert proc.returncode == 0, proc.stderr
    version = subprocess.run([python, "-m", "fishtrack", "--version"], capture_output=True, text=True)
    assert version.returncode == 0 and version.stdout.startswith("fishtrack "), version.stderr
    pip(python, "uninstall", "-y", "fishtrack", cwd=world)
    assert fishtrack_files(purelib) == []
    assert not (purelib / "fishtrack").exists()
