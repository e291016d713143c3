"""The pick state: which frames, which points, in which order; undo and redo.

Pure logic (no files, no network): the server in `fishtrack.picker.server` holds one
`PickState`, the page mirrors its click logic in ``static/picker.js``.

The 2007 protocol (thesis Appendix D, the ``roipoly`` loop) per frame::

    width point 1 -> width point 2 -> head -> tail

``mid`` is the midpoint of the two width points (the script's ``x_m = (x_1 + x_2)/2``)
and ``width_px`` their distance (``F_width``). Departures from the script: the script
only computed the width on the first frame and took ``abs`` of a sum of positive
numbers; here every frame keeps its own width, and coordinates are 0-based with
(0, 0) at the centre of the top-left pixel (MATLAB's ``roipoly`` is 1-based).

Coordinates are image pixels: x right, y down, (0, 0) at the centre of the top-left
pixel, so the image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from fishtrack.errors import PointsError
from fishtrack.schema import POINT_COLUMNS, POINT_SOURCES

#: The click order of one frame.
SLOTS = ("width1", "width2", "head", "tail")
SLOT_LABELS = {
    "width1": "width point 1 (one side of the body at its widest)",
    "width2": "width point 2 (the other side)",
    "head": "head (tip of the snout)",
    "tail": "tail (tip of the tail fin, on the midline)",
}
#: Extra columns the picker writes after the contract's, so a session can resume
#: with the very clicks it made (mid and width alone do not say where they were).
WIDTH_COLUMNS = ("width1_x_px", "width1_y_px", "width2_x_px", "width2_y_px")

Point = tuple[float, float]


def _point(value, *, what: str) -> Point | None:
    """A point from None / (x, y); NaN pairs are None; anything else is an error."""
    if value is None:
        return None
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise PointsError(f"{what}: expected [x, y] in pixels or null, but got {value!r}") from None
    if math.isnan(x) and math.isnan(y):
        return None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PointsError(f"{what}: expected finite pixel coordinates, but got [{x}, {y}]")
    return (x, y)


@dataclass(frozen=True)
class FrameRecord:
    """The points of one frame: the four clicks, where they came from and how good.

    Attributes
    ----------
    width1, width2, head, tail : (x_px, y_px) or None
    source : {'manual', 'auto'}
        'auto' only for rows loaded from an automatic points file and not yet edited.
    quality : float
        In [0, 1]; 1 for manual points, NaN while the frame is empty.
    """

    width1: Point | None = None
    width2: Point | None = None
    head: Point | None = None
    tail: Point | None = None
    source: str = "manual"
    quality: float = float("nan")

    def get(self, slot: str) -> Point | None:
        """The point in `slot` (one of `SLOTS`), None when not placed."""
        return getattr(self, slot)

    def with_point(self, slot: str, xy: Point | None) -> FrameRecord:
        """A copy with `slot` set (or cleared with None); edits make the record manual."""
        if slot not in SLOTS:
            raise PointsError(f"Invalid point '{slot}'. Must be one of: {', '.join(SLOTS)}")
        new = replace(self, **{slot: None if xy is None else (float(xy[0]), float(xy[1]))},
                      source="manual")
        return replace(new, quality=float("nan") if new.is_empty else 1.0)

    @property
    def next_slot(self) -> str | None:
        """The next expected click: the first empty slot in the 2007 order."""
        for slot in SLOTS:
            if self.get(slot) is None:
                return slot
        return None

    @property
    def is_complete(self) -> bool:
        """Whether all four points are placed."""
        return all(self.get(s) is not None for s in SLOTS)

    @property
    def is_empty(self) -> bool:
        """Whether no point is placed."""
        return all(self.get(s) is None for s in SLOTS)

    @property
    def mid(self) -> Point | None:
        """Midpoint of the width points (the script's ``x_m, y_m``)."""
        if self.width1 is None or self.width2 is None:
            return None
        return ((self.width1[0] + self.width2[0]) / 2, (self.width1[1] + self.width2[1]) / 2)

    @property
    def width_px(self) -> float:
        """Distance between the width points (the script's ``F_width``), NaN until both exist."""
        if self.width1 is None or self.width2 is None:
            return float("nan")
        return math.hypot(self.width2[0] - self.width1[0], self.width2[1] - self.width1[1])

    def points_equal(self, other: FrameRecord) -> bool:
        """Whether `other` has the same four points (source and quality aside)."""
        return all(self.get(s) == other.get(s) for s in SLOTS)

    def to_json(self) -> dict:
        """The record as JSON: slot -> [x, y] or null, ``source``, ``quality`` (null for NaN)."""
        out = {s: (None if self.get(s) is None else list(self.get(s))) for s in SLOTS}
        out["source"] = self.source
        out["quality"] = None if math.isnan(self.quality) else self.quality
        return out

    @classmethod
    def from_json(cls, data, *, what: str = "record") -> FrameRecord:
        """Parse ``{"width1": [x, y] | null, ..., "source": "manual"}``; unknown keys are errors."""
        if not isinstance(data, dict):
            raise PointsError(f"{what}: expected an object with keys {list(SLOTS)}, but got {type(data).__name__}")
        unknown = sorted(set(data) - set(SLOTS) - {"source", "quality"})
        if unknown:
            raise PointsError(f"{what}: unknown key(s) {unknown}; "
                              f"expected some of {list(SLOTS) + ['source', 'quality']}")
        source = data.get("source", "manual")
        if source not in POINT_SOURCES:
            raise PointsError(f"{what}: Invalid source {source!r}. Must be one of: {', '.join(POINT_SOURCES)}")
        points = {s: _point(data.get(s), what=f"{what} '{s}'") for s in SLOTS}
        quality = data.get("quality")
        quality = float("nan") if quality is None else float(quality)
        record = cls(**points, source=source, quality=quality)
        if source == "manual":
            record = replace(record, quality=float("nan") if record.is_empty else 1.0)
        return record


def width_points_from(mid: Point, width_px: float, head: Point | None, tail: Point | None) -> tuple[Point, Point]:
    """Two width points whose midpoint is `mid` and distance `width_px`.

    Placed perpendicular to the head-tail axis when both are known, else horizontal; used
    for points files (e.g. from ``fishtrack track``) that carry mid and width but no clicks.
    ``mid`` and ``width_px`` are reproduced exactly.
    """
    half = (width_px if math.isfinite(width_px) else 0.0) / 2
    ux, uy = 1.0, 0.0
    if head is not None and tail is not None:
        ax, ay = head[0] - tail[0], head[1] - tail[1]
        norm = math.hypot(ax, ay)
        if norm > 0:
            ux, uy = -ay / norm, ax / norm
    return (mid[0] - ux * half, mid[1] - uy * half), (mid[0] + ux * half, mid[1] + uy * half)


@dataclass(frozen=True)
class _Change:
    frame: int
    before: FrameRecord
    after: FrameRecord


class PickState:
    """Points of the selected frames of one video, with unlimited undo and redo.

    Parameters
    ----------
    frames : sequence of int
        The selected 0-based frame indices, strictly increasing.
    width, height : int
        Frame size in pixels (points must lie on the image).
    fps : float
        Frame rate, for ``time_s = frame / fps`` (NaN when unknown).
    """

    def __init__(self, frames, *, width: int, height: int, fps: float = float("nan")):
        frames = tuple(int(f) for f in frames)
        if not frames:
            raise PointsError("the frame selection is empty; expected at least one frame to pick")
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise PointsError("the selected frames must be strictly increasing")
        self.frames = frames
        self._index = {f: i for i, f in enumerate(frames)}
        self.width = int(width)
        self.height = int(height)
        self.fps = float(fps) if fps is not None else float("nan")
        self.records: dict[int, FrameRecord] = {}
        self._undo: list[_Change] = []
        self._redo: list[_Change] = []

    # -- access -------------------------------------------------------------------
    def _check_frame(self, frame) -> int:
        try:
            frame = int(frame)
        except (TypeError, ValueError):
            raise PointsError(f"expected a frame index, but got {frame!r}") from None
        if frame not in self._index:
            raise PointsError(
                f"frame {frame} is not in the selection ({len(self.frames)} frames from "
                f"{self.frames[0]} to {self.frames[-1]})"
            )
        return frame

    def _check_on_image(self, xy: Point | None, what: str):
        if xy is None:
            return
        x, y = xy
        if not (-0.5 <= x <= self.width - 0.5 and -0.5 <= y <= self.height - 0.5):
            raise PointsError(
                f"{what} at ({x:.2f}, {y:.2f}) is off the image; expected x in [-0.5, {self.width - 0.5}] "
                f"and y in [-0.5, {self.height - 0.5}]"
            )

    def record(self, frame) -> FrameRecord:
        """The record of `frame` (empty if it has none); PointsError if the frame is not selected."""
        return self.records.get(self._check_frame(frame), FrameRecord())

    def is_done(self, frame) -> bool:
        """Complete and confirmed by a person (auto rows count once accepted)."""
        r = self.record(frame)
        return r.is_complete and r.source == "manual"

    def progress(self) -> tuple[int, int]:
        """(frames done, frames selected)."""
        return sum(self.is_done(f) for f in self.frames), len(self.frames)

    # -- changes (every change goes through set_record, so every change can be undone)
    def set_record(self, frame, record: FrameRecord) -> bool:
        """Replace the record of `frame`; returns whether anything changed."""
        frame = self._check_frame(frame)
        for slot in SLOTS:
            self._check_on_image(record.get(slot), f"frame {frame} {slot}")
        before = self.record(frame)
        if before == record or (before.points_equal(record) and before.source == record.source):
            return False
        self._apply(frame, record)
        self._undo.append(_Change(frame, before, record))
        self._redo.clear()
        return True

    def _apply(self, frame: int, record: FrameRecord):
        if record.is_empty:
            self.records.pop(frame, None)
        else:
            self.records[frame] = record

    def click(self, frame, x: float, y: float) -> str:
        """Place the next expected point of `frame` at (x, y); returns the slot filled."""
        record = self.record(frame)
        slot = record.next_slot
        if slot is None:
            raise PointsError(f"frame {frame} already has all four points; move or clear one first")
        self.set_record(frame, record.with_point(slot, (x, y)))
        return slot

    def move(self, frame, slot: str, x: float, y: float):
        """Place (or move) the `slot` point of `frame` at (x, y) px; the record becomes manual."""
        self.set_record(frame, self.record(frame).with_point(slot, (x, y)))

    def nudge(self, frame, slot: str, dx: float, dy: float):
        """Move a placed point by (dx, dy) px (the arrow keys: 0.5 px)."""
        xy = self.record(frame).get(slot)
        if xy is None:
            raise PointsError(f"frame {frame} has no {slot} point to nudge")
        self.move(frame, slot, xy[0] + dx, xy[1] + dy)

    def clear(self, frame, slot: str | None = None):
        """Remove one point, or all points of the frame when `slot` is None."""
        if slot is None:
            self.set_record(frame, FrameRecord())
        else:
            self.set_record(frame, self.record(frame).with_point(slot, None))

    def previous_with_points(self, frame) -> int | None:
        """The nearest selected frame before `frame` that has any point."""
        i = self._index[self._check_frame(frame)]
        for f in reversed(self.frames[:i]):
            if f in self.records:
                return f
        return None

    def copy_previous(self, frame) -> int | None:
        """Copy the points of the previous frame with points; returns that frame or None."""
        source = self.previous_with_points(frame)
        if source is None:
            return None
        r = self.records[source]
        copied = FrameRecord(r.width1, r.width2, r.head, r.tail)
        copied = replace(copied, quality=1.0)
        self.set_record(frame, copied)
        return source

    def accept(self, frame, proposal: FrameRecord):
        """Accept a proposal: it fills the slots the person has not placed yet."""
        current = self.record(frame)
        merged = current
        for slot in SLOTS:
            if current.get(slot) is None and proposal.get(slot) is not None:
                merged = merged.with_point(slot, proposal.get(slot))
        merged = replace(merged, source="manual", quality=float("nan") if merged.is_empty else 1.0)
        self.set_record(frame, merged)

    def undo(self) -> int | None:
        """Undo the last change; returns the frame it touched, or None if nothing to undo."""
        if not self._undo:
            return None
        change = self._undo.pop()
        self._apply(change.frame, change.before)
        self._redo.append(change)
        return change.frame

    def revert_last(self) -> None:
        """Take back the last change without keeping it for redo (a save that failed)."""
        change = self._undo.pop()
        self._apply(change.frame, change.before)

    def redo(self) -> int | None:
        """Redo the last undone change; returns the frame it touched, or None if nothing to redo."""
        if not self._redo:
            return None
        change = self._redo.pop()
        self._apply(change.frame, change.after)
        self._undo.append(change)
        return change.frame

    @property
    def can_undo(self) -> bool:
        """Whether there is a change to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """Whether there is an undone change to redo."""
        return bool(self._redo)

    # -- navigation -----------------------------------------------------------------
    def step(self, frame, n: int = 1) -> int:
        """The selected frame `n` positions after (n < 0: before) `frame`, clamped to the ends."""
        i = self._index[self._check_frame(frame)] + int(n)
        return self.frames[min(max(i, 0), len(self.frames) - 1)]

    def next_undone(self, frame) -> int | None:
        """The next selected frame (after `frame`, wrapping round) that is not done."""
        i = self._index[self._check_frame(frame)]
        order = self.frames[i + 1:] + self.frames[:i + 1]
        return next((f for f in order if not self.is_done(f)), None)

    # -- assistance -------------------------------------------------------------------
    def predict(self, frame) -> FrameRecord | None:
        """Linear extrapolation of every point from the two nearest earlier frames that have it.

        With only one earlier frame the point stays where it was (constant position);
        with none, there is no prediction. DLTdv8 offers the same linear predictor.
        """
        frame = self._check_frame(frame)
        earlier = [f for f in self.frames[:self._index[frame]] if f in self.records]
        predicted = {}
        for slot in SLOTS:
            known = [(f, self.records[f].get(slot)) for f in earlier if self.records[f].get(slot) is not None]
            if not known:
                continue
            f1, p1 = known[-1]
            if len(known) == 1:
                xy = p1
            else:
                f0, p0 = known[-2]
                t = (frame - f1) / (f1 - f0)
                xy = (p1[0] + t * (p1[0] - p0[0]), p1[1] + t * (p1[1] - p0[1]))
            x = min(max(xy[0], -0.5), self.width - 0.5)
            y = min(max(xy[1], -0.5), self.height - 0.5)
            predicted[slot] = (x, y)
        if not predicted:
            return None
        return FrameRecord(**predicted, source="manual", quality=float("nan"))

    # -- tables -------------------------------------------------------------------
    def to_points_df(self) -> pd.DataFrame:
        """One row per selected frame in points.csv columns, plus the width-click columns.

        Frames without points are rows of NaN (missing, never 0).
        """
        rows = []
        for f in self.frames:
            r = self.records.get(f, FrameRecord())
            mid = r.mid or (np.nan, np.nan)
            head = r.head or (np.nan, np.nan)
            tail = r.tail or (np.nan, np.nan)
            w1 = r.width1 or (np.nan, np.nan)
            w2 = r.width2 or (np.nan, np.nan)
            rows.append({
                "frame": f, "time_s": f / self.fps if self.fps > 0 else np.nan,
                "head_x_px": head[0], "head_y_px": head[1], "mid_x_px": mid[0], "mid_y_px": mid[1],
                "tail_x_px": tail[0], "tail_y_px": tail[1], "width_px": r.width_px,
                "source": r.source, "quality": r.quality,
                "width1_x_px": w1[0], "width1_y_px": w1[1], "width2_x_px": w2[0], "width2_y_px": w2[1],
            })
        df = pd.DataFrame(rows, columns=list(POINT_COLUMNS) + list(WIDTH_COLUMNS))
        df["frame"] = df["frame"].astype(np.int64)
        return df

    def load_points_df(self, df: pd.DataFrame, *, path="points file"):
        """Fill the state from a validated points table of exactly the selected frames.

        Refuses (PointsError, nothing merged) a table whose frames are not this selection.
        Rows without width-click columns (e.g. from ``fishtrack track``) get width points
        rebuilt from ``mid`` and ``width_px`` (see `width_points_from`). Loading is not an
        undoable change.
        """
        frames = tuple(int(f) for f in df["frame"])
        if frames != self.frames:
            raise PointsError(f"'{path}' {describe_mismatch(frames, self.frames)}; refusing to merge: "
                              "use the same frame selection (start, end, step), or another points file")
        records = {}
        has_width = all(c in df.columns for c in WIDTH_COLUMNS)
        if has_width:  # extra columns come through the reader as text
            df = df.copy()
            for column in WIDTH_COLUMNS:
                text = df[column].astype(str).str.strip()
                values = pd.to_numeric(text.where(~text.str.lower().isin(["", "nan"]), "nan"), errors="coerce")
                bad = values.isna() & ~text.str.lower().isin(["", "nan"])
                if bad.any():
                    row = int(np.flatnonzero(bad.to_numpy())[0])
                    raise PointsError(f"'{path}' column '{column}' row {row + 2}: expected a number, "
                                      f"but got {text.iloc[row]!r}")
                df[column] = values.to_numpy(dtype=float)
        for row in df.itertuples(index=False):
            row = row._asdict()
            what = f"'{path}' frame {row['frame']}"

            def pt(prefix, row=row, what=what):
                return _point((row[f"{prefix}_x_px"], row[f"{prefix}_y_px"]), what=f"{what} {prefix}")

            head, tail, mid = pt("head"), pt("tail"), pt("mid")
            w1 = pt("width1") if has_width else None
            w2 = pt("width2") if has_width else None
            if mid is not None and (w1 is None or w2 is None):
                w1, w2 = width_points_from(mid, float(row["width_px"]), head, tail)
            quality = float(row["quality"]) if row.get("quality") is not None else float("nan")
            record = FrameRecord(w1, w2, head, tail, source=str(row["source"]), quality=quality)
            if record.is_empty:
                continue
            if record.source == "manual":
                record = replace(record, quality=1.0)
            for slot in SLOTS:
                self._check_on_image(record.get(slot), f"{what} {slot}")
            records[int(row["frame"])] = record
        self.records = records
        self._undo.clear()
        self._redo.clear()


def describe_mismatch(found, expected) -> str:
    """'holds frames 0..40 (11), but this session selects 0..20 (21)' and the like."""
    def fmt(frames):
        frames = list(frames)
        if not frames:
            return "no frames"
        steps = {b - a for a, b in zip(frames, frames[1:])}
        step = f" step {steps.pop()}" if len(steps) == 1 else ""
        return f"frames {frames[0]} to {frames[-1]}{step} ({len(frames)})"
    return f"holds {fmt(found)}, but this session selects {fmt(expected)}"


def session_identity(*, video_name: str, n_frames: int, width: int, height: int, frames) -> dict:
    """What ties a points file to one video and one selection (stored in ``<points>.pick.json``)."""
    frames = [int(f) for f in frames]
    steps = sorted({b - a for a, b in zip(frames, frames[1:])})
    return {
        "video_name": str(video_name), "n_frames": int(n_frames), "width": int(width), "height": int(height),
        "start": frames[0], "end": frames[-1], "step": steps[0] if len(steps) == 1 else None,
        "n_selected": len(frames),
    }


def check_identity(stored: dict, current: dict, *, points_path) -> None:
    """Refuse a points file picked on another video or another frame selection."""
    video = stored.get("video_name")
    if video != current["video_name"] or stored.get("n_frames") != current["n_frames"] \
            or (stored.get("width"), stored.get("height")) != (current["width"], current["height"]):
        raise PointsError(
            f"'{points_path}' was picked on '{video}' ({stored.get('n_frames')} frames, "
            f"{stored.get('width')}x{stored.get('height')}), but this video is '{current['video_name']}' "
            f"({current['n_frames']} frames, {current['width']}x{current['height']}); refusing to merge: "
            "give another points file"
        )
    keys = ("start", "end", "step", "n_selected")
    if any(stored.get(k) != current[k] for k in keys):
        def fmt(d):
            return f"frames {d.get('start')} to {d.get('end')} step {d.get('step')} ({d.get('n_selected')} frames)"
        raise PointsError(
            f"'{points_path}' was picked on {fmt(stored)}, but this session selects {fmt(current)}; "
            "refusing to merge: use the same frame selection (start, end, step), or another points file"
        )
