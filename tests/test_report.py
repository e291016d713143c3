"""Per-trial and multi-trial reports: files written, every summary value shown, links, errors."""
import base64
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import fishtrack
from fishtrack.errors import OutputError, PointsError, UsageError
from fishtrack.io.tables import write_csv, write_json, write_text
from fishtrack.report import html as report
from fishtrack.schema import SUMMARY_KEYS
from fishtrack.video.reader import write_video

try:
    from tests.test_plotting import A_M, F_HZ, FPS, L_M, PPM, R_M, U_M_PER_S, circle_trial
except ImportError:  # tests/ is not a package
    from test_plotting import A_M, F_HZ, FPS, L_M, PPM, R_M, U_M_PER_S, circle_trial

FAST_DPI = 60


def circle_summary(n, **extra):
    t_end = (n - 1) / FPS
    summary = {
        "px_per_m": PPM, "fps": FPS, "n_frames": n, "n_frames_missing": 0, "body_length_m": L_M,
        "tail_beat_hz": F_HZ, "tail_amplitude_m": A_M, "tail_h1_m": 0.01026, "tail_h2_m": 0.0130,
        "head_amplitude_m": 0.3 * A_M, "head_tail_phase_deg": 114.59155902616465, "distance_m": U_M_PER_S * t_end,
        "mean_speed_m_per_s": U_M_PER_S, "mean_speed_bl_per_s": U_M_PER_S / L_M, "turn_radius_m": R_M,
        "turn_radius_bl": R_M / L_M, "mean_turn_rate_deg_per_s": 11.459155902616464,
        "calibration": {"px_per_m": PPM, "method": "body-width", "px_per_m_spread": 0.0123},
    }
    summary.update(extra)
    return summary


class _Collect(HTMLParser):
    """Rows of the results table (data-key -> value cell text) and every img src / a href."""

    def __init__(self):
        super().__init__()
        self.rows, self.imgs, self.links, self._key, self._in_value = {}, [], [], None, False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "tr" and "data-key" in attrs:
            self._key = attrs["data-key"]
        if tag == "td" and self._key and "value" in attrs.get("class", "").split():
            self._in_value = True
            self.rows[self._key] = ""
        if tag == "img":
            self.imgs.append(attrs["src"])
        if tag == "a":
            self.links.append(attrs["href"])

    def handle_endtag(self, tag):
        if tag == "td":
            self._in_value = False
        if tag == "tr":
            self._key = None

    def handle_data(self, data):
        if self._in_value:
            self.rows[self._key] += data


def parse(path):
    collector = _Collect()
    collector.feed(Path(path).read_text(encoding="utf-8"))
    return collector


def _trial(tmp_path, n=90, name="trial", **kwargs):
    kin, pts = circle_trial(n)
    out = tmp_path / name
    summary = circle_summary(n)
    path = report.write_trial_report(out, points=pts, kinematics=kin, summary=summary,
                                     config={"trial_name": "Clear Bass F", "selection": {"start": 0, "step": 1}},
                                     dpi=FAST_DPI, **kwargs)
    return path, summary, kin, pts


def test_units_follow_the_naming_convention():
    assert report.unit_of("tail_beat_hz") == "Hz"
    assert report.unit_of("mean_speed_bl_per_s") == "BL/s"
    assert report.unit_of("mean_speed_m_per_s") == "m/s"
    assert report.unit_of("turn_radius_bl") == "BL"
    assert report.unit_of("thrust_n") == "N"
    assert report.unit_of("n_frames_missing") == "frames"
    assert report.unit_of("model_rms_error_pct") == "%"
    assert report.unit_of("calibration.px_per_m") == "px/m"
    assert report.unit_of("mean_turn_rate_deg_per_s") == "deg/s"


def test_every_contract_summary_key_has_a_unit_or_is_a_count():
    for key in SUMMARY_KEYS:
        assert report.unit_of(key), key


VIDEO_INFO = {"path": "runs/clear_bass.avi", "width": 720, "height": 480, "fps": 29.97, "n_frames": 400,
              "codec": "MJPG"}


@pytest.fixture(scope="module")
def trial_report(tmp_path_factory):
    """One report shared by the read-only tests below: (path, summary); points.csv and
    legacy.json exist in the folder beforehand, the other data files do not."""
    root = tmp_path_factory.mktemp("report")
    write_text("frame\n", root / "trial" / "points.csv")
    write_json({"a": 1}, root / "trial" / "legacy.json")
    path, summary, _, _ = _trial(root, video_info=VIDEO_INFO, legacy={"totalDist": 0.305, "units": {}})
    return path, summary


def test_trial_report_shows_every_summary_value(trial_report):
    path, summary = trial_report
    assert path.name == "report.html"
    page = parse(path)
    flat = dict(report.flatten_summary(summary))
    assert set(SUMMARY_KEYS) <= set(page.rows)
    for key, value in flat.items():
        shown = page.rows[key].strip()
        if isinstance(value, str):
            assert shown == value
        else:
            assert float(shown) == pytest.approx(value, rel=1e-5), key


def test_trial_report_figures_exist_and_are_pngs(trial_report):
    path, _ = trial_report
    page = parse(path)
    assert len(page.imgs) == 10  # figures 1-10 (no model, no closed loop)
    for src in page.imgs:
        png = (path.parent / src).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (path.parent / "figures").glob("*.png"))[0] == "fig01_tracks.png"


def test_png_at_300_dpi(tmp_path):
    from fishtrack.io.figures import save_figure
    from fishtrack.report import plots as plotting

    kin, _ = circle_trial(30)
    saved = save_figure(plotting.plot_speed(kin), tmp_path / "speed.png")
    png = saved.png.read_bytes()
    assert int.from_bytes(png[16:20], "big") == saved.width_px == round(6.4 * 300)
    assert int.from_bytes(png[20:24], "big") == round(4.0 * 300)
    assert not (tmp_path / "speed.svg").exists()
    svg = save_figure(plotting.plot_speed(kin), tmp_path / "speed2.png", svg=True, dpi=50).svg
    assert svg.read_text().lstrip().startswith("<?xml")
    import inspect
    assert inspect.signature(report.write_trial_report).parameters["dpi"].default == 300


def test_lateral_figure_titled_with_trial_and_frequency(tmp_path):
    kin, pts = circle_trial(60)
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=circle_summary(60), name="Clear Bass F")
    lateral = next(e for e in entries if e.slug == "lateral")
    assert lateral.figure.axes[0].get_title() == "Clear Bass F 2.0 Hz"


def test_header_names_video_calibration_source_version_and_config(trial_report):
    path, _ = trial_report
    text = path.read_text(encoding="utf-8")
    assert "clear_bass.avi" in text and "720&times;480 px" in text and "29.97 frames/s" in text
    assert "method: body-width" in text and "spread: 0.0123" in text
    assert "auto: 90 frames" in text
    assert f"<td>{fishtrack.__version__}</td>" in text
    assert "&quot;trial_name&quot;: &quot;Clear Bass F&quot;" in text  # the full config, escaped JSON
    assert "The 2007 script's numbers" in text and 'data-legacy="totalDist"' in text


def test_missing_optional_columns_leave_a_note_not_a_crash(tmp_path):
    kin, pts = circle_trial(60, extra=False)
    path = report.write_trial_report(tmp_path, points=pts, kinematics=kin, summary=circle_summary(60), config={},
                                     dpi=FAST_DPI)
    text = path.read_text(encoding="utf-8")
    assert "Not drawn: the distance figure needs one of the columns" in text
    assert "Not drawn: the acceleration figure" in text
    assert "No model comparison ran" in text
    assert len(parse(path).imgs) == 6  # tracks, lateral, speed, heading, turn radius, spectrum


def test_fits_are_mapped_to_pixels_by_the_measured_points(tmp_path):
    kin, pts = circle_trial(60)
    fits = report._fits_in_pixels(pts, kin)
    # points were made as x_px = 500 x_m + 400, y_px = -500 y_m + 300
    np.testing.assert_allclose(fits["mid"][0], kin["mid_fit_x_m"] * PPM + 400.0, atol=1e-6)
    np.testing.assert_allclose(fits["tail"][1], -kin["tail_fit_y_m"] * PPM + 300.0, atol=1e-6)


def test_data_links_only_for_present_files(trial_report):
    links = parse(trial_report[0]).links
    assert "points.csv" in links and "legacy.json" in links
    assert "kinematics.csv" not in links and "points_dlc.csv" not in links


def test_self_contained_inlines_the_same_pngs(tmp_path):
    kin, pts = circle_trial(30, extra=False)
    path = report.write_trial_report(tmp_path, points=pts, kinematics=kin, summary=circle_summary(30), config={},
                                     self_contained=True, dpi=FAST_DPI)
    srcs = parse(path).imgs
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    first = base64.b64decode(srcs[0].split(",", 1)[1])
    assert first == (path.parent / "figures" / "fig01_tracks.png").read_bytes()


def test_model_figures_with_rms_error(tmp_path):
    """With a real `compare_with_model` result: the model's lines are its simulation and the
    RMS on the figure is the RMS of the plotted error."""
    from fishtrack.model.compare import compare_with_model

    kin, pts = circle_trial(60)
    comparison = compare_with_model(kin, bias=1.0)
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=circle_summary(60),
                                         comparison=comparison)
    by_slug = {e.slug: e for e in entries}
    assert [by_slug[s].label for s in ("model_trajectory", "model_heading", "model_position", "model_error")] == [
        "11a", "11b", "11c", "11d"]
    ax_x, ax_y = by_slug["model_position"].figure.axes[:2]
    np.testing.assert_array_equal(ax_y.get_lines()[1].get_ydata(), comparison.simulated["y_m"].to_numpy())
    np.testing.assert_array_equal(ax_x.get_lines()[0].get_ydata(), comparison.measured["x_m"].to_numpy())
    assert ax_y.get_xlabel() == "Time [s]" and "[m]" in ax_x.get_ylabel() and "[m]" in ax_y.get_ylabel()
    ax = by_slug["model_trajectory"].figure.axes[0]
    model_line = next(line for line in ax.get_lines() if line.get_label() == "Model")
    np.testing.assert_array_equal(model_line.get_xdata(), comparison.simulated["x_m"].to_numpy())
    error = comparison.measured["error_m"].to_numpy()
    rms = float(np.sqrt(np.nanmean(error ** 2)))
    assert f"RMS position error {rms:.4g} m" in ax.get_title()
    err_ax = by_slug["model_error"].figure.axes[0]
    np.testing.assert_array_equal(err_ax.get_lines()[0].get_ydata(), error)
    assert "bias B = 1" in by_slug["model_heading"].caption
    assert "closed_loop" not in by_slug


def test_closed_loop_figure_when_a_reference_exists(tmp_path):
    kin, pts = circle_trial(60)
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=circle_summary(60),
                                         config={"heading_ref_deg": 90.0})
    closed = next(e for e in entries if e.slug == "closed_loop")
    ref = next(line for line in closed.figure.axes[0].get_lines() if line.get_label() == "Reference")
    np.testing.assert_allclose(ref.get_ydata(), 90.0)


def _disc_video(tmp_path, n=30, h=96, w=160):
    """A dark disc (radius 6 px) moving right 4 px per frame at y = 48 on a light background
    (lossless FFV1), and points on its centre."""
    xs = 20 + 4 * np.arange(n)
    yy, xx = np.mgrid[0:h, 0:w]
    frames = []
    for x in xs:
        f = np.full((h, w, 3), 220, np.uint8)
        f[(xx - x) ** 2 + (yy - 48) ** 2 <= 36] = 30
        frames.append(f)
    video = write_video(tmp_path / "disc.avi", frames, fps=FPS, codec="ffv1")
    kin, pts = circle_trial(n)
    for key in ("head", "mid", "tail"):
        pts[f"{key}_x_px"], pts[f"{key}_y_px"] = xs.astype(float), 48.0
    return video, xs, kin, pts


def test_figure_one_draws_the_video_under_the_tracks(tmp_path):
    """The composite shows the disc at each of the six sampled frames, and nowhere else."""
    video, xs, kin, pts = _disc_video(tmp_path)
    n, h, w = len(xs), 96, 160
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=circle_summary(n), video_path=video)
    tracks = entries[0]
    image = tracks.figure.axes[0].get_images()[0].get_array()
    assert image.shape == (h, w, 3)
    sampled = [0, 6, 12, 17, 23, 29]  # 6 frames spread over 0..29
    for k in sampled:
        assert image[48, xs[k], 0] < 150, k  # the disc is there (as a ghost: 220 + 0.55 (30 - 220) = 115)
    assert image[48, xs[3], 0] > 180  # frame 3 was not sampled: background there
    assert image[10, 10, 0] > 180  # background
    assert "frames 0, 6, 12, 17, 23, 29 composited" in tracks.caption


def test_figure_one_over_the_log_trajectory_map(tmp_path):
    video, xs, kin, pts = _disc_video(tmp_path, n=12)
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=circle_summary(12), video_path=video,
                                         background="trajectory-map")
    image = entries[0].figure.axes[0].get_images()[0].get_array()
    assert image.shape == (96, 160) and set(np.unique(image)) <= {0.0, 1.0}
    # LoG zero crossings ring each disc: along y = 48 there are edges within 2 px of x +/- 6
    row = np.asarray(image[48])
    for x in xs:
        assert row[x - 8:x - 3].max() == 1.0 or row[x + 3:x + 9].max() == 1.0, x
    assert np.asarray(image[5:20, :]).max() == 0.0  # flat background: no edges
    assert "the LoG trajectory map of 12 frames (0 to 11)" in entries[0].caption


def test_bad_background_choice_lists_the_valid_ones(tmp_path):
    kin, pts = circle_trial(30)
    with pytest.raises(UsageError, match="Invalid background 'movie'. Must be one of: frames, trajectory-map, none"):
        report.write_trial_report(tmp_path, points=pts, kinematics=kin, summary=circle_summary(30), config={},
                                  background="movie")
    assert not (tmp_path / "report.html").exists()


def test_unreadable_video_falls_back_to_blank_axes(tmp_path):
    kin, pts = circle_trial(30)
    bad = tmp_path / "broken.avi"
    bad.write_bytes(b"not a video")
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=circle_summary(30), video_path=bad)
    assert entries[0].figure is not None and not entries[0].figure.axes[0].get_images()
    assert "blank axes (the video could not be read" in entries[0].caption


def test_report_write_failure_is_one_line_and_keeps_the_old_report(tmp_path):
    out = tmp_path / "t"
    old = write_text("<html>old</html>", out / "report.html")
    write_text("I am a file, not a folder", out / "figures")
    kin, pts = circle_trial(30)
    with pytest.raises(OutputError, match="cannot write '.*figures/fig01_tracks.png'"):
        report.write_trial_report(out, points=pts, kinematics=kin, summary=circle_summary(30), config={},
                                  dpi=FAST_DPI)
    assert old.read_text() == "<html>old</html>"


def test_report_without_kinematics_is_an_error(tmp_path):
    with pytest.raises(PointsError, match="without a kinematics table"):
        report.write_trial_report(tmp_path, points=None, kinematics=None, summary={}, config={})
    with pytest.raises(PointsError, match=r"lacks column 'time_s' \(expected the columns of kinematics.csv, but got "
                                          r"\['x', 'y'\]\)"):
        report.write_trial_report(tmp_path, points=None, kinematics=pd.DataFrame({"x": [1.0], "y": [2.0]}),
                                  summary={}, config={})
    assert not (tmp_path / "report.html").exists() and not (tmp_path / "figures").exists()


# == multi-trial summary =============================================================================
def _write_trial_dir(root, name, bias, radius_m, n=60):
    kin, pts = circle_trial(n)
    kin = kin.assign(mid_x_m=kin["mid_x_m"] * radius_m / R_M, mid_y_m=kin["mid_y_m"] * radius_m / R_M)
    summary = circle_summary(n, bias=bias, turn_radius_m=radius_m, model_rms_error_m=0.02 + bias / 100,
                             model_rms_error_pct=3.5 + bias)
    d = root / name
    write_json(summary, d / "summary.json")
    write_csv(kin, d / "kinematics.csv")
    write_text("<!DOCTYPE html><html><head><link rel=\"icon\" href=\"data:,\"></head><body>trial</body></html>",
               d / "report.html")
    return d, summary


def test_summary_report_table_csv_trajectories_and_failures(tmp_path):
    dirs, summaries = [], []
    for i, bias in enumerate((0.0, 1.0, 1.2, 1.4)):
        d, s = _write_trial_dir(tmp_path, f"B{bias}", bias, 0.3 + 0.1 * i)
        dirs.append(d)
        summaries.append(s)
    failed = tmp_path / "broken"
    write_text("VideoError: could not read frame 12 of 'broken.avi'\n", failed / "error.txt")
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "SUMMARY.html"
    path = report.write_summary_report([*dirs, failed, empty], out, failures=[("lost.avi", "worker died")])
    assert path == out
    table = pd.read_csv(tmp_path / "SUMMARY.csv")
    assert list(table["trial"]) == ["B0.0", "B1.0", "B1.2", "B1.4"]
    np.testing.assert_allclose(table["bias"], [0.0, 1.0, 1.2, 1.4])
    np.testing.assert_allclose(table["tail_h1_m"], 0.01026)
    np.testing.assert_allclose(table["turn_radius_m"], [0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(table["model_rms_error_pct"], [3.5, 4.5, 4.7, 4.9], rtol=1e-6)
    text = out.read_text(encoding="utf-8")
    assert "could not read frame 12 of &#x27;broken.avi&#x27;" in text
    assert "no summary.json" in text and "worker died" in text
    assert "4 trials, 3 failed" in text
    page = parse(out)
    assert page.imgs == ["SUMMARY_figures/trajectories.png", "SUMMARY_figures/headings.png"]
    assert (tmp_path / "SUMMARY_figures" / "trajectories.png").read_bytes()[:4] == b"\x89PNG"
    assert "B0.0/report.html" in page.links and "SUMMARY.csv" in page.links


def test_summary_trial_without_model_shows_na(tmp_path):
    d = tmp_path / "plain"
    write_json(circle_summary(30), d / "summary.json")
    table = report.summary_table([report.read_trial_dir(d)])
    assert np.isnan(table.loc[0, "model_rms_error_m"]) and np.isnan(table.loc[0, "bias"])
    report.write_summary_report([d], tmp_path / "S.html")
    assert "n/a" in (tmp_path / "S.html").read_text()


def test_summary_report_shows_each_trials_intervals(tmp_path):
    # two trials: one with intervals on H1, H2, the frequency and the radius, one without any
    d = tmp_path / "with"
    write_json(circle_summary(30, tail_h1_m_ci95=[0.0095, 0.0110], tail_h2_m_ci95=[0.0121, 0.0139],
                              tail_beat_hz_ci95=[F_HZ - 0.01, F_HZ + 0.01], turn_radius_bl_ci95=[None, None]),
               d / "summary.json")
    plain = tmp_path / "plain"
    write_json(circle_summary(30), plain / "summary.json")
    out = tmp_path / "S.html"
    report.write_summary_report([d, plain], out)
    table = pd.read_csv(tmp_path / "S.csv").set_index("trial")
    np.testing.assert_allclose(table.loc["with", ["tail_h1_m_ci95_low", "tail_h1_m_ci95_high"]], [0.0095, 0.0110])
    np.testing.assert_allclose(table.loc["with", ["tail_h2_m_ci95_low", "tail_h2_m_ci95_high"]], [0.0121, 0.0139])
    assert np.isnan(table.loc["with", "turn_radius_bl_ci95_low"]) and np.isnan(table.loc["plain", "tail_h1_m_ci95_low"])
    assert "tail_h1_m_ci95_low" in table.columns and "bias_ci95_low" not in table.columns  # the bias has none
    text = out.read_text(encoding="utf-8")
    row = text[text.index('data-trial="with"'):]
    row = row[:row.index("</tr>")]
    assert 'data-col="tail_h1_m_ci95">0.0095 to 0.011</td>' in row
    assert 'data-col="tail_h2_m_ci95">0.0121 to 0.0139</td>' in row
    assert 'data-col="turn_radius_bl_ci95">n/a</td>' in row
    assert text.count("<th>95 % interval</th>") == len(report.SUMMARY_INTERVAL_COLUMNS) >= 5


def test_summary_report_bad_input(tmp_path):
    with pytest.raises(UsageError, match="at least one trial folder, but got none"):
        report.write_summary_report([], tmp_path / "S.html")
    with pytest.raises(PointsError, match="no such trial folder: '.*nowhere'"):
        report.write_summary_report([tmp_path / "nowhere"], tmp_path / "S.html")
    with pytest.raises(UsageError, match=r"expected an \.html file, but got '.*S\.csv'"):
        report.write_summary_report([tmp_path], tmp_path / "S.csv")


def test_corrupt_kinematics_lists_the_trial_as_failed(tmp_path):
    d = tmp_path / "bad"
    write_json(circle_summary(30), d / "summary.json")
    write_text("x,y\n1,2\n", d / "kinematics.csv")
    report.write_summary_report([d], tmp_path / "S.html")
    assert "lacks column &#x27;time_s&#x27;" in (tmp_path / "S.html").read_text()


def test_cli_report(tmp_path, monkeypatch, capsys):
    import logging
    import warnings

    from fishtrack.app import cli

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # cli.main replaces it
    monkeypatch.setattr(logging, "basicConfig", lambda **kw: None)
    d, _ = _write_trial_dir(tmp_path, "one", 1.0, 0.4)
    out = tmp_path / "S.html"
    assert cli.main(["report", str(d), "--out", str(out)]) in (0, None)
    assert out.is_file() and (tmp_path / "S.csv").is_file()
    assert capsys.readouterr().err == ""
    bad = subprocess.run([sys.executable, "-m", "fishtrack", "report", str(tmp_path / "missing"), "--out", str(out)],
                         capture_output=True, text=True)
    assert bad.returncode == 1
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and "no such trial folder" in lines[0] and "Traceback" not in bad.stderr


def test_gappy_trial_without_frequency_still_reports(tmp_path):
    kin, pts = circle_trial(60, extra=False)
    value_cols = [c for c in kin.columns if c not in ("frame", "time_s")]
    kin.loc[20:29, value_cols] = np.nan  # ten frames lost
    pts.loc[20:29, ["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px"]] = np.nan
    summary = circle_summary(60, tail_beat_hz=None, n_frames_missing=10)
    path = report.write_trial_report(tmp_path, points=pts, kinematics=kin, summary=summary, config={},
                                     dpi=FAST_DPI)
    page = parse(path)
    assert page.rows["tail_beat_hz"].strip() == "n/a" and page.rows["n_frames_missing"].strip() == "10"
    assert "the tail-beat frequency could not be determined" in path.read_text(encoding="utf-8")
    assert len(page.imgs) == 6


def test_names_and_values_are_html_escaped(tmp_path):
    kin, pts = circle_trial(30, extra=False)
    summary = circle_summary(30, trial_name="<script>alert(1)</script>", note="a & b")
    path = report.write_trial_report(tmp_path, points=pts, kinematics=kin, summary=summary, config={},
                                     dpi=FAST_DPI)
    text = path.read_text(encoding="utf-8")
    assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert parse(path).rows["note"] == "a & b"


def test_summary_trial_without_kinematics_is_a_row_but_no_line(tmp_path):
    d = tmp_path / "nokin"
    write_json(circle_summary(30, bias=0.5), d / "summary.json")
    d2, _ = _write_trial_dir(tmp_path, "withkin", 1.0, 0.4)
    report.write_summary_report([d, d2], tmp_path / "S.html")
    table = pd.read_csv(tmp_path / "S.csv")
    assert list(table["trial"]) == ["nokin", "withkin"] and table["bias"].tolist() == [0.5, 1.0]


def test_summary_json_that_is_not_an_object_is_a_failure(tmp_path):
    d = tmp_path / "list"
    write_text("[1, 2]\n", d / "summary.json")
    report.write_summary_report([d], tmp_path / "S.html")
    assert "holds a list; expected an object" in (tmp_path / "S.html").read_text()


def test_a_batch_folder_stands_for_its_trials(tmp_path):
    batch = tmp_path / "batch"
    for i, bias in enumerate((0.0, 1.0)):
        _write_trial_dir(batch, f"t{i}", bias, 0.4)
    write_text("VideoError: truncated\n", batch / "t2" / "error.txt")
    write_json(circle_summary(30), batch / ".t3.partial" / "summary.json")  # unfinished: not a trial yet
    (batch / "notes").mkdir()
    write_json([{"trial": "t4", "video": "t4.avi", "error": "worker\nkilled"},
                {"trial": "t2", "video": "t2.avi", "error": "VideoError: truncated"}], batch / "failures.json")
    report.write_summary_report([batch], tmp_path / "S.html")
    assert pd.read_csv(tmp_path / "S.csv")["trial"].tolist() == ["t0", "t1"]
    text = (tmp_path / "S.html").read_text()
    assert "VideoError: truncated" in text and "t3" not in text and "notes" not in text
    assert text.count("VideoError: truncated") == 1 and "<td>t4</td><td>worker killed</td>" in text
    assert "2 trials, 2 failed" in text


def test_a_malformed_failures_json_is_a_clear_error(tmp_path):
    _write_trial_dir(tmp_path / "batch", "t0", 0.0, 0.4)
    write_json({"oops": 1}, tmp_path / "batch" / "failures.json")
    with pytest.raises(PointsError, match="failures.json' is not a batch failure list"):
        report.write_summary_report([tmp_path / "batch"], tmp_path / "S.html")


def test_every_figure_is_drawn_from_real_kinematics():
    """Guards the column names: fishtrack.kinematics.analysis' own output must feed figures 1-10."""
    from fishtrack.kinematics.analysis import compute_kinematics

    kin_in, pts = circle_trial(240)
    world = kin_in[["frame"] + [f"{k}_{a}_m" for k in ("head", "mid", "tail") for a in ("x", "y")]]
    kin, summary = compute_kinematics(world, fps=FPS, body_length_m=L_M)
    entries = report.build_trial_figures(points=pts, kinematics=kin, summary=summary)
    notes = {e.label: e.note for e in entries if e.note and e.number <= 10}
    assert notes == {}
    assert {e.number for e in entries if e.figure is not None} == set(range(1, 11))
    fits = report._fits_in_pixels(pts, kin)
    assert set(fits) == {"head", "mid", "tail"}


def test_legacy_scalars_beside_fishtrack_values():
    legacy = {"totalDist": 0.3051, "turnRad": -1.24, "scaleFactor_source": "first-frame width",
              "headDist": [0.1, 0.2], "units": {"totalDist": "m", "turnRad": "body lengths"}, "notes": "x"}
    text = report._legacy_table(legacy, circle_summary(30))
    assert 'data-legacy="totalDist"><td><code>totalDist</code></td><td class="value num">0.3051</td><td>m</td>' in text
    assert "<code>turn_radius_bl</code> = 1.9685 BL" in text  # 0.5 m / 0.254 m
    assert 'data-legacy="headDist"' not in text and 'data-legacy="notes"' not in text


class _Intervals(HTMLParser):
    """The 95 % interval cell of each results row (data-key -> text)."""

    def __init__(self):
        super().__init__()
        self.cells, self._key, self._in = {}, None, False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "tr" and "data-key" in attrs:
            self._key = attrs["data-key"]
        if tag == "td" and self._key and "ci95" in attrs.get("class", "").split():
            self._in, self.cells[self._key] = True, ""

    def handle_endtag(self, tag):
        self._in = False if tag == "td" else self._in

    def handle_data(self, data):
        if self._in:
            self.cells[self._key] += data


def test_intervals_are_shown_beside_their_values(tmp_path):
    kin, pts = circle_trial(90)
    summary = circle_summary(90, tail_beat_hz_ci95=[1.875, 2.125], turn_radius_bl_ci95=[None, None],
                             mean_speed_m_per_s_ci95=[0.1, 0.2],
                             ci95_missing={"turn_radius_bl": "no path figures (too_short)"})
    path = report.write_trial_report(tmp_path / "t", points=pts, kinematics=kin, summary=summary, config={},
                                     dpi=FAST_DPI)
    text = path.read_text(encoding="utf-8")
    cells = _Intervals()
    cells.feed(text)
    assert cells.cells["tail_beat_hz"] == "1.875 to 2.125"
    assert cells.cells["mean_speed_m_per_s"] == "0.1 to 0.2"
    assert cells.cells["turn_radius_bl"] == "n/a (no path figures (too_short))"
    assert cells.cells["tail_amplitude_m"] == ""  # no interval given: an empty cell
    # the pairs are not repeated as rows of their own
    assert "tail_beat_hz_ci95" not in parse(path).rows and "ci95_missing.turn_radius_bl" not in parse(path).rows
