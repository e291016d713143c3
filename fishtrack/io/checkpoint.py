"""A long run's progress on disk: done rows in numbered parts and the state to go on from.

A checkpoint folder holds ``part-NNNNN.npz`` files (the rows done since the previous
checkpoint, as named arrays) and ``state.pkl``: which run it belongs to (a key: the
video's fingerprint and the options), how many parts are done, and the caller's state
(pickled). Each file is written beside its target and renamed over it
(`fishtrack.io.tables.atomic_path`), and a part is written before the state that counts
it, so a run killed at any instant (SIGKILL included) leaves the previous checkpoint or
the new one, never half of one. A part beyond the state's count (killed between the
two writes) is ignored and written again.

A run tracked in chunks by several processes records only its chunk layout in its
``state.pkl`` (`Checkpoint.save_layout`); each chunk keeps a checkpoint of its own in a
subfolder.

The state file is a pickle: load only checkpoints this program wrote (it lives in the
run's own output folder).
"""
from __future__ import annotations

import hashlib
import pickle
import shutil
from pathlib import Path

import numpy as np

from fishtrack.errors import OutputError
from fishtrack.io.tables import atomic_path

CHECKPOINT_FORMAT = 1
_STATE = "state.pkl"
_FINGERPRINT_BYTES = 1 << 20  # hashed at each end of a video: its identity without reading an hour of it


def file_fingerprint(path) -> dict:
    """What identifies a file's content cheaply: its size and the SHA-256 of its first and
    last MB (a folder or glob of images: the sorted names and sizes of its files)."""
    path = Path(path)
    if path.is_file():
        size = path.stat().st_size
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            digest.update(f.read(_FINGERPRINT_BYTES))
            f.seek(max(0, size - _FINGERPRINT_BYTES))
            digest.update(f.read(_FINGERPRINT_BYTES))
        return {"size_bytes": size, "sha256_ends": digest.hexdigest()}
    files = sorted(path.iterdir()) if path.is_dir() else sorted(path.parent.glob(path.name))
    listing = "\n".join(f"{p.name} {p.stat().st_size}" for p in files if p.is_file())
    return {"n_files": len(files), "sha256_listing": hashlib.sha256(listing.encode()).hexdigest()}


def key_differences(saved: dict, current: dict, prefix: str = "") -> list[str]:
    """The dotted names of the entries that differ between two nested key dicts."""
    out = []
    for name in sorted(set(saved) | set(current), key=str):
        a, b = saved.get(name), current.get(name)
        if isinstance(a, dict) and isinstance(b, dict):
            out += key_differences(a, b, f"{prefix}{name}.")
        elif a != b:
            out.append(f"{prefix}{name}")
    return out


class Checkpoint:
    """The checkpoint folder `directory` of the run identified by `key` (a dict of plain values)."""

    def __init__(self, directory, key: dict):
        self.directory = Path(directory)
        self.key = {"format": CHECKPOINT_FORMAT, **key}
        self.n_parts = 0

    def saved_key(self) -> dict | None:
        """The key of the checkpoint on disk (None: there is none)."""
        saved = self._read_state()
        return None if saved is None else saved["key"]

    def _read_state(self) -> dict | None:
        path = self.directory / _STATE
        if not path.exists():
            return None
        try:
            with open(path, "rb") as f:
                return pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
            raise OutputError(f"cannot read the checkpoint '{path}': {exc}; delete the folder "
                              f"'{self.directory}' (or run with --no-resume) to start again") from exc

    def saved_layout(self) -> dict | None:
        """The chunk layout recorded on disk by `save_layout` (None: none, e.g. a one-process run's)."""
        saved = self._read_state()
        return None if saved is None else saved.get("layout")

    def save_layout(self, layout: dict) -> None:
        """Record the chunk layout of a run tracked in chunks (its chunks save their own parts)."""
        record = {"key": self.key, "n_parts": 0, "state": pickle.dumps(None), "layout": layout}
        with atomic_path(self.directory / _STATE) as tmp:
            with open(tmp, "wb") as f:
                pickle.dump(record, f, protocol=pickle.HIGHEST_PROTOCOL)

    def load(self) -> tuple[list[dict], object] | None:
        """(the done parts, each a dict of arrays, in order; the state saved with the last),
        or None when there is no checkpoint. The caller compares `saved_key` first."""
        saved = self._read_state()
        if saved is None:
            return None
        parts = []
        for k in range(saved["n_parts"]):
            try:
                with np.load(self._part_path(k), allow_pickle=False) as part:
                    parts.append({name: part[name] for name in part.files})
            except (OSError, ValueError) as exc:
                raise OutputError(f"cannot read the checkpoint part '{self._part_path(k)}': {exc}; delete the "
                                  f"folder '{self.directory}' (or run with --no-resume) to start again") from exc
        self.n_parts = saved["n_parts"]
        return parts, pickle.loads(saved["state"])

    def save(self, part: dict, state) -> None:
        """Add one part (a dict of arrays, the rows done since the last save), then the
        state to go on from after it."""
        state_bytes = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        with atomic_path(self._part_path(self.n_parts)) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **part)
        record = {"key": self.key, "n_parts": self.n_parts + 1, "state": state_bytes}
        with atomic_path(self.directory / _STATE) as tmp:
            with open(tmp, "wb") as f:
                pickle.dump(record, f, protocol=pickle.HIGHEST_PROTOCOL)
        self.n_parts += 1

    def remove(self) -> None:
        """Delete the checkpoint folder (the run it was for is complete, or starts again)."""
        if self.directory.exists():
            try:
                (self.directory / _STATE).unlink(missing_ok=True)  # first: a half-deleted folder is no checkpoint
                shutil.rmtree(self.directory)
                self.n_parts = 0
            except OSError as exc:
                raise OutputError(f"cannot delete the checkpoint '{self.directory}': {exc.strerror or exc}") from exc

    def _part_path(self, k: int) -> Path:
        return self.directory / f"part-{k:05d}.npz"


__all__ = ["Checkpoint", "file_fingerprint", "key_differences", "CHECKPOINT_FORMAT"]
