"""Every main command says on stdout where its outputs went, terminal or not; --quiet silences it.

The commands run as a script runs them: a real process whose stdout and stderr are
pipes (not a terminal). The headline figures that ``analyze`` prints are checked against
the bundled sample's exact ground truth, and every path printed must exist.
"""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

SAMPLE = Path(__file__).resolve().parents[1] / "sample_videos" / "straight.avi"
TRUTH = json.loads(SAMPLE.with_suffix(".truth.json").read_text())["truth"]


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fishtrack", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def assert_no_progress_bar(proc):
    # tqdm draws with carriage returns and "it/s"; off a terminal there must be none
    assert "\r" not in proc.stderr and "it/s" not in proc.stderr, proc.stderr


def printed_paths(stdout: str) -> list[str]:
    return re.findall(r"(?:wrote|summary|trial|failures) (\S+\.(?:html|csv|json|toml|avi))", stdout)


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("outputs")
    proc = run("analyze", SAMPLE, "--out", "demo", "--bias", "0", cwd=cwd)
    return cwd, proc


def test_analyze_prints_the_report_path_and_true_headline_figures(analysed):
    cwd, proc = analysed
    assert proc.returncode == 0, proc.stderr
    assert_no_progress_bar(proc)
    first, headline = proc.stdout.splitlines()[:2]
    assert "demo/report.html" in first and (cwd / "demo" / "report.html").is_file()
    figures = dict(re.findall(r"(tail beat|tail amplitude|mean speed|distance) ([0-9.]+)", headline))
    assert 3 <= len(figures) <= 5, headline
    assert float(figures["tail beat"]) == pytest.approx(TRUTH["tail_beat_hz"], abs=0.05)  # 2 Hz by construction
    assert float(figures["tail amplitude"]) == pytest.approx(TRUTH["tail_amplitude_m"], rel=0.15)
    assert float(figures["distance"]) == pytest.approx(TRUTH["distance_m"], rel=0.05)
    assert "Hz" in headline and " m/s" in headline and " m;" in headline  # units beside the numbers


def test_quiet_silences_stdout_but_writes_everything(tmp_path):
    proc = run("analyze", SAMPLE, "--out", "q", "--end", "89", "--no-report", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    assert (tmp_path / "q" / "summary.json").is_file()
    proc = run("--quiet", "simulate", "--out", "s.csv", "--duration", "1", cwd=tmp_path)  # the global flag too
    assert proc.returncode == 0 and proc.stdout == "" and (tmp_path / "s.csv").is_file()


def test_track_simulate_report_batch_print_their_outputs(analysed, tmp_path):
    cwd, _ = analysed
    commands = [
        ("track", SAMPLE, "--out", tmp_path / "tr", "--end", "59"),
        ("simulate", "--out", tmp_path / "sim.csv", "--duration", "2"),
        ("report", cwd / "demo", "--out", tmp_path / "S.html"),
        ("batch", SAMPLE, "--out", tmp_path / "b", "--end", "59", "--no-report"),
        ("synth", tmp_path / "syn.avi", "--set", "n_frames=10"),
    ]
    for args in commands:
        proc = run(*args, cwd=tmp_path)
        assert proc.returncode == 0, (args, proc.stderr)
        assert_no_progress_bar(proc)
        assert proc.stdout.startswith(f"fishtrack {args[0]}: "), proc.stdout
        paths = printed_paths(proc.stdout)
        assert paths, proc.stdout
        for path in paths:
            assert Path(path).exists(), (args[0], path)
    track_line = run("track", SAMPLE, "--out", tmp_path / "tr2", "--end", "59", cwd=tmp_path).stdout
    assert "(60 frames, 0 without a fish)" in track_line  # --end is inclusive: frames 0..59


def test_version_and_commit_are_recorded(analysed, tmp_path):
    import fishtrack

    cwd, _ = analysed
    summary = json.loads((cwd / "demo" / "summary.json").read_text())
    assert summary["fishtrack_version"] == fishtrack.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+", fishtrack.__version__)
    commit = summary["fishtrack_commit"]
    checkout = Path(fishtrack.__file__).resolve().parents[1]
    if (checkout / ".git").exists():  # run from a checkout: its HEAD
        head = subprocess.run(["git", "-C", checkout, "rev-parse", "HEAD"], capture_output=True, text=True).stdout
        assert commit.split("+")[0] == head.strip()
    else:
        assert commit is None
    proc = run("track", SAMPLE, "--out", tmp_path / "tr", "--end", "9", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    track = json.loads((tmp_path / "tr" / "track.json").read_text())
    assert track["fishtrack_version"] == fishtrack.__version__ and track["fishtrack_commit"] == commit
