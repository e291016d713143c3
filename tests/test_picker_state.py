"""The pick state, without a server or a browser: click order, geometry, undo/redo,
prediction, tables, and the refusal of points files that belong elsewhere."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishtrack.errors import PointsError
from fishtrack.io.tables import read_points_csv, write_points_csv
from fishtrack.picker.state import (
    SLOTS,
    FrameRecord,
    PickState,
    check_identity,
    session_identity,
    width_points_from,
)
from fishtrack.schema import POINT_COLUMNS


def make_state(frames=(0, 4, 8, 12), width=200, height=100, fps=25.0):
    return PickState(frames, width=width, height=height, fps=fps)


def test_click_order_is_width1_width2_head_tail_and_mid_width_are_hand_values():
    s = make_state()
    filled = [s.click(4, *xy) for xy in [(10, 20), (16, 28), (40, 24), (2, 24)]]
    assert filled == ["width1", "width2", "head", "tail"]
    r = s.record(4)
    assert r.mid == (13.0, 24.0)  # midpoint of (10, 20) and (16, 28)
    assert r.width_px == 10.0  # a 6-8-10 triangle
    assert r.head == (40.0, 24.0) and r.tail == (2.0, 24.0)
    assert r.is_complete and r.next_slot is None
    with pytest.raises(PointsError, match="already has all four points"):
        s.click(4, 1, 1)


def test_next_expected_click_after_clearing_is_the_cleared_slot():
    s = make_state()
    for xy in [(10, 20), (16, 28), (40, 24)]:
        s.click(0, *xy)
    assert s.record(0).next_slot == "tail"
    s.clear(0, "width1")
    assert s.record(0).next_slot == "width1"
    assert s.record(0).mid is None and math.isnan(s.record(0).width_px)
    s.click(0, 11, 19)
    assert s.record(0).width1 == (11.0, 19.0) and s.record(0).next_slot == "tail"


def test_unlimited_undo_and_redo_and_a_new_change_clears_redo():
    s = make_state(frames=range(0, 40, 2), width=500, height=500)
    history = []
    for i, f in enumerate(s.frames):
        for k in range(4):
            s.click(f, 10 + i, 20 + k)
            history.append(s.to_points_df())
    assert s.progress() == (20, 20)
    n = 0
    while s.undo() is not None:
        n += 1
    assert n == 80 and s.records == {} and s.progress() == (0, 20)
    for k in range(80):
        assert s.redo() is not None
        pd.testing.assert_frame_equal(s.to_points_df(), history[k])
    assert s.redo() is None
    s.undo()
    s.nudge(38, "head", 0.5, 0)
    assert not s.can_redo  # a new change after undo drops the redo branch


def test_undo_returns_the_frame_it_touched():
    s = make_state()
    s.click(0, 1, 1)
    s.click(8, 2, 2)
    assert s.undo() == 8 and s.undo() == 0 and s.undo() is None
    assert s.redo() == 0


def test_nudge_moves_by_exactly_half_a_pixel_and_stays_undoable():
    s = make_state()
    s.click(0, 10.25, 20.75)
    s.nudge(0, "width1", 0.5, 0)
    s.nudge(0, "width1", 0, -0.5)
    assert s.record(0).width1 == (10.75, 20.25)
    s.undo()
    assert s.record(0).width1 == (10.75, 20.75)
    with pytest.raises(PointsError, match="no head point to nudge"):
        s.nudge(0, "head", 0.5, 0)


def test_points_off_the_image_and_frames_outside_the_selection_are_refused():
    s = make_state(width=200, height=100)
    s.click(0, -0.5, 99.5)  # the outer corners of the corner pixels are on the image
    with pytest.raises(PointsError, match=r"off the image; expected x in \[-0.5, 199.5\]"):
        s.click(0, 200, 10)
    with pytest.raises(PointsError, match="frame 5 is not in the selection"):
        s.click(5, 1, 1)
    assert s.record(0).width2 is None  # the refused click left nothing behind


def test_copy_previous_copies_the_nearest_earlier_frame_with_points():
    s = make_state()
    for xy in [(10, 20), (16, 28), (40, 24), (2, 24)]:
        s.click(0, *xy)
    assert s.copy_previous(8) == 0  # frame 4 has no points: frame 0 is the nearest
    assert s.record(8).points_equal(s.record(0))
    assert s.copy_previous(0) is None
    s.undo()
    assert s.record(8).is_empty


def test_accept_fills_only_the_slots_not_yet_placed():
    s = make_state()
    s.click(4, 10, 20)
    proposal = FrameRecord((1, 1), (3, 3), (50, 50), (5, 5), source="auto", quality=0.9)
    s.accept(4, proposal)
    r = s.record(4)
    assert r.width1 == (10.0, 20.0) and r.width2 == (3.0, 3.0) and r.tail == (5.0, 5.0)
    assert r.source == "manual" and r.quality == 1.0


def test_prediction_is_linear_extrapolation_from_the_last_two_frames():
    s = make_state(frames=(0, 4, 8, 12, 16))
    # uniform motion: x = 10 + 2 * frame, y constant; the tail only on frame 4
    for f in (0, 4):
        s.click(f, 10 + 2 * f, 30)
    s.move(4, "tail", 7, 8)
    p = s.predict(8)
    assert p.width1 == (26.0, 30.0)  # 18 + (8 - 4) / (4 - 0) * (18 - 10)
    assert p.tail == (7.0, 8.0)  # seen once: stays where it was
    assert p.width2 is None and p.head is None
    s.click(8, 27, 31)  # frame 12 uses frames 4 and 8, not 0
    assert s.predict(16).width1 == pytest.approx((18 + 12 / 4 * 9, 30 + 12 / 4 * 1))
    assert s.predict(0) is None


def test_prediction_is_clamped_to_the_image():
    s = make_state(frames=(0, 1, 2), width=50, height=50)
    s.click(0, 10, 10)
    s.click(1, 45, 10)
    assert s.predict(2).width1 == (49.5, 10.0)


def test_points_table_has_one_row_per_selected_frame_nan_for_missing():
    s = make_state(fps=25.0)
    for xy in [(10, 20), (16, 28), (40, 24), (2, 24)]:
        s.click(4, *xy)
    s.click(8, 5, 6)
    df = s.to_points_df()
    assert list(df.columns[:len(POINT_COLUMNS)]) == list(POINT_COLUMNS)
    assert df["frame"].tolist() == [0, 4, 8, 12]
    assert df["time_s"].tolist() == [0.0, 0.16, 0.32, 0.48]
    row = df.set_index("frame").loc[4]
    assert (row.mid_x_px, row.mid_y_px, row.width_px) == (13.0, 24.0, 10.0)
    assert (row.source, row.quality) == ("manual", 1.0)
    assert df.set_index("frame").loc[0, list(POINT_COLUMNS[2:9])].isna().all()
    assert np.isnan(df.set_index("frame").loc[8, "mid_x_px"])  # one width point: no mid yet
    assert df.set_index("frame").loc[8, "width1_x_px"] == 5.0


def test_table_round_trip_through_the_csv_file_restores_every_click(tmp_path):
    s = make_state()
    for xy in [(10.5, 20.25), (16.125, 28), (40, 24.75), (2, 24)]:
        s.click(4, *xy)
    s.click(12, 3.5, 4.5)
    path = write_points_csv(s.to_points_df(), tmp_path / "p.csv")
    t = make_state()
    t.load_points_df(read_points_csv(path), path=path)
    assert t.records == s.records
    assert not t.can_undo  # loading is not an undoable change


def test_loading_a_table_of_other_frames_is_refused_not_merged():
    s = make_state(frames=(0, 4, 8, 12))
    other = make_state(frames=(0, 2, 4, 6)).to_points_df()
    with pytest.raises(PointsError, match=r"'p.csv' holds frames 0 to 6 step 2 \(4\), but this session "
                                          r"selects frames 0 to 12 step 4 \(4\); refusing to merge"):
        s.load_points_df(other, path="p.csv")
    assert s.records == {}


def test_table_without_width_clicks_rebuilds_them_keeping_mid_and_width_exactly():
    # e.g. a points.csv from `fishtrack track`: mid and width_px, no clicks
    df = pd.DataFrame({
        "frame": [0, 4], "time_s": [0.0, 0.16],
        "head_x_px": [50.0, np.nan], "head_y_px": [20.0, np.nan],
        "mid_x_px": [30.0, 60.0], "mid_y_px": [20.0, 40.0],
        "tail_x_px": [10.0, np.nan], "tail_y_px": [20.0, np.nan],
        "width_px": [8.0, 6.0], "source": ["auto", "auto"], "quality": [0.3, 0.9],
    })
    s = make_state(frames=(0, 4))
    s.load_points_df(df)
    r0 = s.record(0)
    assert r0.mid == (30.0, 20.0) and r0.width_px == 8.0
    assert r0.width1[0] == r0.width2[0] == 30.0  # perpendicular to the horizontal body axis
    assert r0.source == "auto" and r0.quality == 0.3
    assert s.record(4).mid == (60.0, 40.0) and s.record(4).width_px == 6.0
    assert s.progress() == (0, 2)  # auto rows are not "done" until a person accepts them
    s.accept(0, FrameRecord())
    assert s.record(0).source == "manual" and s.progress() == (1, 2)


@pytest.mark.parametrize("axis_deg", [0, 30, 90, 135, 250])
def test_rebuilt_width_points_are_perpendicular_to_the_body(axis_deg):
    a = math.radians(axis_deg)
    head, tail = (50 + 20 * math.cos(a), 50 + 20 * math.sin(a)), (50 - 20 * math.cos(a), 50 - 20 * math.sin(a))
    w1, w2 = width_points_from((50.0, 50.0), 7.0, head, tail)
    assert math.hypot(w2[0] - w1[0], w2[1] - w1[1]) == pytest.approx(7.0)
    assert ((w1[0] + w2[0]) / 2, (w1[1] + w2[1]) / 2) == pytest.approx((50.0, 50.0))
    dot = (w2[0] - w1[0]) * (head[0] - tail[0]) + (w2[1] - w1[1]) * (head[1] - tail[1])
    assert dot == pytest.approx(0.0, abs=1e-9)


def test_identity_refuses_another_video_and_another_selection():
    here = session_identity(video_name="a.avi", n_frames=120, width=320, height=240, frames=range(0, 100, 4))
    check_identity(dict(here), here, points_path="p.csv")
    with pytest.raises(PointsError, match=r"'p.csv' was picked on 'b.avi' \(120 frames, 320x240\), but this "
                                          r"video is 'a.avi'"):
        check_identity(dict(here, video_name="b.avi"), here, points_path="p.csv")
    with pytest.raises(PointsError, match="was picked on 'a.avi' \\(90 frames"):
        check_identity(dict(here, n_frames=90), here, points_path="p.csv")
    other = session_identity(video_name="a.avi", n_frames=120, width=320, height=240, frames=range(0, 100, 2))
    with pytest.raises(PointsError, match="was picked on frames 0 to 98 step 2 .* but this session selects "
                                          "frames 0 to 96 step 4"):
        check_identity(other, here, points_path="p.csv")


@pytest.mark.parametrize("data, message", [
    ({"width1": [1, "x"]}, "expected \\[x, y\\] in pixels or null"),
    ({"head": [1, float("inf")]}, "expected finite pixel coordinates"),
    ({"nose": [1, 2]}, "unknown key\\(s\\) \\['nose'\\]"),
    ({"source": "truth"}, "Invalid source 'truth'. Must be one of: auto, manual"),
    ([1, 2], "expected an object"),
])
def test_bad_records_from_the_page_are_refused(data, message):
    with pytest.raises(PointsError, match=message):
        FrameRecord.from_json(data)


def test_empty_or_unordered_selection_is_refused():
    with pytest.raises(PointsError, match="selection is empty"):
        PickState([], width=10, height=10)
    with pytest.raises(PointsError, match="strictly increasing"):
        PickState([4, 2], width=10, height=10)


def test_navigation_steps_and_next_undone_wraps_round():
    s = make_state(frames=(0, 4, 8, 12))
    assert s.step(4, 1) == 8 and s.step(4, 10) == 12 and s.step(4, -10) == 0
    for f in (8,):
        for xy in [(1, 1), (2, 2), (3, 3), (4, 4)]:
            s.click(f, *xy)
    assert s.next_undone(4) == 12 and s.next_undone(12) == 0 and s.next_undone(0) == 4


_ops = st.lists(st.tuples(st.sampled_from(["click", "nudge", "clear", "copy", "undo", "redo"]),
                          st.sampled_from([0, 4, 8]), st.sampled_from(SLOTS),
                          st.floats(0, 99), st.floats(0, 49)), max_size=40)


@settings(max_examples=60, deadline=None)
@given(_ops)
def test_undoing_everything_always_returns_to_the_start_and_redo_replays_it(ops):
    s = make_state(frames=(0, 4, 8), width=100, height=50)
    for op, f, slot, x, y in ops:
        try:
            if op == "click":
                s.click(f, x, y)
            elif op == "nudge":
                s.nudge(f, slot, 0.5, -0.5)
            elif op == "clear":
                s.clear(f, slot)
            elif op == "copy":
                s.copy_previous(f)
            elif op == "undo":
                s.undo()
            else:
                s.redo()
        except PointsError:
            pass  # refused changes (full frame, off image, nothing to nudge) change nothing
    end = dict(s.records)
    n_undone = 0
    while s.undo() is not None:
        n_undone += 1
    assert s.records == {}
    for _ in range(n_undone):
        s.redo()
    assert s.records == end
