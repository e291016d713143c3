"""Many trials at once: a local process pool or a Dask cluster; resumable, fault tolerant.

Each trial is analysed exactly as ``fishtrack analyze`` does it (`pipeline.run_analyze`),
into ``OUT/<trial>/``. The work unit is one trial: `run_trial`, a plain picklable
function that the local `concurrent.futures.ProcessPoolExecutor` and a Dask
``distributed.Client`` both run unchanged.

Resuming and idempotence
------------------------
A trial is written into ``OUT/.<trial>.partial/``; its completion marker ``done.json``
(input size and modification time, the options, the list of files) is written last, and
only then is the folder renamed to ``OUT/<trial>/``. So ``OUT/<trial>/`` is always
complete or absent, whenever the batch is killed. A rerun skips a trial whose marker
matches the current input and options and is newer than the input (``force`` redoes
it), and redoes the rest. A trial killed mid-way goes on from the tracking checkpoint
its ``.partial`` folder holds (``track.checkpoint``, `fishtrack.app.track.track_checkpoint`),
when that checkpoint is of the same video and options; everything else in the folder
is emptied first (`_resumable_dir`).

Faults
------
One failing trial never stops the others: its error becomes one line in the results.
Every trial has a deadline (``timeout_s``): in a pool worker a ``SIGALRM`` timer raises
`TrialTimeout` between two Python steps (at most one frame's decode late), and a
`faulthandler` watchdog kills the worker process outright if it is stuck inside C code
(a decoder that never returns) 30 s past the deadline. In a Dask worker thread the
deadline is an asynchronous exception raised in that thread. Pool workers run under an
address-space limit (``memory_limit_mb``, `resource.RLIMIT_AS`) so a pathological file
fails its own trial with ``MemoryError`` instead of swapping the machine. A worker that
dies (crash, kill, watchdog) fails only the trial that killed it: a trial stopped by the
watchdog is recognised by its idle ``.partial`` folder and fails at once; the other
trials that were in flight are rerun one by one in fresh processes to find the culprit.

Long trials
-----------
With the default analysis and ``workers > 1`` the pool hands spare processes to long
trials: `plan_trial_workers` gives a trial ``k`` processes (``analyze --workers k``: its
frames tracked in ``k`` chunks with exact seams) when that shortens the batch by the
cost model `estimated_finish_frames`, and the processes in use never exceed ``workers``.
Trials start longest first. Chunk processes are forked by the trial's pool worker, so
they inherit its address-space limit; they are killed with it at the deadline, by the
watchdog or by any kill of the worker (``PR_SET_PDEATHSIG``), never left running.
"""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import functools
import heapq
import inspect
import json
import math
import multiprocessing
import os
import re
import resource
import signal
import sys
import threading
import time
import traceback
import warnings
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

import cv2
from tqdm.auto import tqdm

from fishtrack.app.analyze import run_analyze
from fishtrack.app.manifest import (
    ManifestEntry,
    batch_lock,
    fresh_dir,
    input_fingerprint,
    marker_files_intact,
    publish_dir,
    read_done_marker,
    read_manifest,
    remove_tree,
    write_done_marker,
)
from fishtrack.app.track import CHECKPOINT_DIR, track_checkpoint
from fishtrack.config import CalibrationConfig, SelectionConfig, TrackConfig, config_to_dict
from fishtrack.errors import FishtrackError, OutputError, UsageError
from fishtrack.io.tables import write_json
from fishtrack.points import parallel
from fishtrack.report.html import write_summary_report
from fishtrack.version import provenance
from fishtrack.video.reader import open_video

#: Default per-trial deadline, seconds (``--timeout-s``; 0 or None disables it).
DEFAULT_TIMEOUT_S = 3600.0
#: How long past the deadline the hard watchdog waits before killing a stuck worker.
HARD_TIMEOUT_GRACE_S = 30.0
#: Distinct warnings kept per trial (a damaged file can warn on every frame).
MAX_WARNINGS_PER_TRIAL = 20


class TrialTimeout(BaseException):
    """Raised inside a trial that ran past its deadline.

    A `BaseException`, so that ``except Exception`` blocks in the stages cannot swallow it.
    """


@dataclass(frozen=True)
class Trial:
    """One trial of a batch: the video and everything `run_analyze` needs.

    Attributes
    ----------
    name : str
        The trial's folder name under the batch's output folder.
    video : str
        Video file, image folder or glob (on a path every worker can read).
    selection : SelectionConfig
    calibration : CalibrationConfig
    bias : float or None
        The tail bias B; when given the model comparison runs.
    source : str
        Where the options came from (a manifest line), for messages.
    """

    name: str
    video: str
    selection: SelectionConfig = SelectionConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    bias: float | None = None
    source: str = ""

    def options(self) -> dict:
        """The options that decide the trial's outputs (recorded in ``done.json``)."""
        return json.loads(json.dumps({
            "selection": config_to_dict(self.selection),
            "calibration": config_to_dict(self.calibration),
            "bias": self.bias,
        }))


@dataclass
class TrialResult:
    """What became of one trial.

    ``status`` is ``'done'`` (analysed now), ``'skipped'`` (complete and up to date from
    an earlier run) or ``'failed'`` (``error`` holds the one-line reason; ``traceback``
    the developer's detail for unexpected errors, never shown to the user). ``workers``
    is the processes the trial was given (see `plan_trial_workers`); ``resumed`` whether
    it went on from the checkpoint of an earlier, killed run.
    """

    name: str
    video: str
    status: str
    error: str | None = None
    warnings: list = field(default_factory=list)
    elapsed_s: float = float("nan")
    trial_dir: str | None = None
    traceback: str | None = None
    workers: int = 1
    resumed: bool = False

    def to_dict(self) -> dict:
        """Return the result as plain JSON-ready values."""
        return dataclasses.asdict(self)


# == planning =================================================================================
_NAME_BAD = re.compile(r"[^A-Za-z0-9._+-]+")


def trial_name_for(video: str) -> str:
    """The default trial name: the video file's name without suffix.

    A folder of images gives the folder's name; a glob such as ``run1/img_*.tif`` gives
    ``run1``. Characters other than letters, digits and ``._+-`` become ``_``.
    """
    path = Path(str(video).rstrip("/\\"))
    if any(ch in path.name for ch in "*?["):
        base = path.parent.name or "images"
    elif path.suffix and not path.is_dir():
        base = path.stem
    else:
        base = path.name
    name = _NAME_BAD.sub("_", base).strip("._") or "trial"
    return name


def plan_trials(videos=(), *, manifest: list[ManifestEntry] = (), selection: SelectionConfig = SelectionConfig(),
                calibration: CalibrationConfig = CalibrationConfig()) -> list[Trial]:
    """The trials of a batch: the VIDEOs (or, with none, the manifest's), with their options.

    A manifest entry applies to the VIDEO with the same resolved path (or, failing that,
    the same file name). Options it leaves out come from `selection` and `calibration`
    (the command line).

    Raises
    ------
    UsageError
        When there are no trials, or two trials would share a folder name.
    """
    by_path = {os.path.realpath(e.video): e for e in manifest}
    by_name = Counter(os.path.basename(e.video) for e in manifest)
    used = set()
    pairs = []
    if videos:
        seen = set()
        for video in videos:
            video = str(video)
            real = os.path.realpath(video)
            if real in seen:
                warnings.warn(f"'{video}' is given twice; analysing it once")
                continue
            seen.add(real)
            entry = by_path.get(real)
            if entry is None and by_name[os.path.basename(video)] == 1:
                entry = next(e for e in manifest if os.path.basename(e.video) == os.path.basename(video))
            if entry is not None:
                used.add(id(entry))
            pairs.append((video, entry))
        unused = [e for e in manifest if id(e) not in used]
        if unused:
            warnings.warn(
                f"the manifest lists {len(unused)} video(s) not given on the command line, e.g. "
                f"'{unused[0].video}' ({unused[0].line}); they are not analysed"
            )
    else:
        pairs = [(e.video, e) for e in manifest]
    if not pairs:
        raise UsageError("batch needs VIDEO files, or a --manifest listing them")

    trials = []
    for video, entry in pairs:
        opts = entry.options if entry is not None else {}
        sel = dataclasses.replace(
            selection,
            **{k: opts[k] for k in ("start", "end", "step", "fps") if k in opts},
        )
        cal = dataclasses.replace(
            calibration,
            **{k: opts[k] for k in ("body_width_m", "body_length_m") if k in opts},
        )
        name = opts.get("name") or trial_name_for(video)
        trials.append(Trial(name=name, video=video, selection=sel, calibration=cal, bias=opts.get("bias"),
                            source=entry.line if entry is not None else "command line"))
    names = Counter(t.name for t in trials)
    for name, count in names.items():
        if count > 1:
            clash = [t.video for t in trials if t.name == name]
            raise UsageError(
                f"{count} videos would share the trial folder '{name}' ('{clash[0]}' and '{clash[1]}'); "
                f"give them distinct 'name's in a --manifest"
            )
    return trials


def check_up_to_date(trial: Trial, out_dir, *, make_report: bool = False) -> tuple[bool, str]:
    """Whether ``out_dir/<trial>`` holds complete outputs newer than the input, with the same options.

    With `make_report`, a trial analysed without its report is not up to date.

    Returns
    -------
    (up_to_date, reason) : the reason says why not (or ``'complete'``).
    """
    final = Path(out_dir) / trial.name
    marker = read_done_marker(final)
    if marker is None:
        return False, "not analysed yet"
    if marker.get("options") != trial.options():
        return False, "options changed"
    if make_report and not marker.get("make_report", False):
        return False, "report missing"
    now = input_fingerprint(trial.video)
    recorded = marker.get("input") or {}
    if now["size_bytes"] is None:
        return False, "input missing"
    if (recorded.get("size_bytes"), recorded.get("mtime_ns")) != (now["size_bytes"], now["mtime_ns"]):
        return False, "input changed"
    try:
        marker_mtime_ns = (final / "done.json").stat().st_mtime_ns
    except OSError:
        return False, "not analysed yet"
    if marker_mtime_ns < now["mtime_ns"]:
        return False, "outputs older than the input"
    if not marker_files_intact(final, marker):
        return False, "outputs incomplete"
    return True, "complete"


# == one trial (the task every worker runs) ====================================================
def _one_line(message) -> str:
    return " ".join(str(message).split())


def _default_analyze(video, **kwargs):
    """`run_analyze` of one trial (a module-level function, so it pickles by name)."""
    return run_analyze(video, **kwargs)


_IN_POOL_WORKER = False
_DEVNULL = None


def _init_pool_worker(memory_limit_mb):
    """Pool-worker start-up: one OpenCV thread, the JPEG check loaded, the address-space limit, the
    hard watchdog's sink."""
    global _IN_POOL_WORKER, _DEVNULL
    _IN_POOL_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    with contextlib.suppress(Exception):
        cv2.setNumThreads(1)
    with contextlib.suppress(Exception):  # the MJPG frame check's compiled code, outside any trial's deadline
        from fishtrack.video.jpeg_check import warm_up

        warm_up()
    if memory_limit_mb:
        limit = int(memory_limit_mb * 2**20)
        _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard != resource.RLIM_INFINITY:
            limit = min(limit, hard)
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    _DEVNULL = open(os.devnull, "w")  # noqa: SIM115 - the watchdog writes here for the worker's life
    if sys.platform.startswith("linux"):
        os.register_at_fork(after_in_child=functools.partial(_die_with_parent, os.getpid()))


def _die_with_parent(parent_pid):
    """In a process forked by a pool worker (a trial's chunk): SIGKILL it when the worker dies.

    A worker stopped by SIGKILL, the watchdog or the pool's terminate cannot stop its
    children itself; the kernel does it (``prctl(PR_SET_PDEATHSIG)``, Linux).
    """
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:  # the worker died before prctl took effect
        os._exit(1)


def _kill_children():
    """SIGKILL this pool worker's child processes (a timed-out trial's chunks) and reap them."""
    children = multiprocessing.active_children()
    for child in children:
        with contextlib.suppress(Exception):
            child.kill()
    for child in children:
        with contextlib.suppress(Exception):
            child.join(5)


@contextlib.contextmanager
def _deadline(timeout_s, hard_grace_s=HARD_TIMEOUT_GRACE_S):
    """Raise `TrialTimeout` in the current thread when `timeout_s` seconds have passed."""
    if not timeout_s:
        yield
        return
    if threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer"):
        def on_alarm(signum, frame):
            if _IN_POOL_WORKER:  # the trial's chunk processes first, so that nothing waits on them
                _kill_children()
            raise TrialTimeout(timeout_s)

        previous = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, float(timeout_s))
        if _IN_POOL_WORKER:
            import faulthandler

            faulthandler.dump_traceback_later(float(timeout_s) + float(hard_grace_s), exit=True,
                                              file=_DEVNULL)
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
            if _IN_POOL_WORKER:
                import faulthandler

                faulthandler.cancel_dump_traceback_later()
        return
    # A worker thread (Dask): an asynchronous exception, raised at the thread's next Python step.

    thread_id = threading.get_ident()
    lock = threading.Lock()
    finished = []

    def fire():
        with lock:
            if not finished:
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(TrialTimeout))

    timer = threading.Timer(float(timeout_s), fire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        with lock:
            finished.append(True)
        timer.cancel()


def run_trial(trial: Trial, out_dir, *, timeout_s: float | None = DEFAULT_TIMEOUT_S, analyze=None,
              make_report: bool = True, hard_grace_s: float = HARD_TIMEOUT_GRACE_S,
              workers: int = 1) -> TrialResult:
    """Analyse one trial into ``out_dir/<trial.name>/`` (the task every worker runs).

    Never raises for a bad trial: the error comes back, as one line, in the result.

    Parameters
    ----------
    trial : Trial
    out_dir : str or Path
        The batch's output folder (shared by all workers).
    timeout_s : float or None
        The trial's deadline, seconds; None or 0 for none.
    analyze : callable, optional
        The analysis, called as ``analyze(video, out_dir=..., selection=..., calibration=...,
        bias=..., make_report=..., trial_name=..., progress=False)``; default
        `fishtrack.app.pipeline.run_analyze`. Must be picklable (a module-level function).
    make_report : bool
        Whether each trial writes its own ``report.html``.
    hard_grace_s : float
        In a pool worker, seconds past the deadline after which the watchdog kills the
        process (for a decoder stuck in C code).
    workers : int
        Processes for this trial; above 1 it is passed on as ``analyze(..., workers=k)``
        (the analysis must take a ``workers`` parameter, see `accepts_workers`).

    Returns
    -------
    TrialResult
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    final = out_dir / trial.name
    partial = out_dir / f".{trial.name}.partial"
    analyze = analyze or _default_analyze
    error = tb = None
    resumed = False
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with _deadline(timeout_s, hard_grace_s):
                before = input_fingerprint(trial.video)
                resumed, workers = _resumable_dir(partial, trial, workers, default=analyze is _default_analyze)
                extra = {"workers": int(workers)} if workers > 1 else {}
                analyze(trial.video, out_dir=partial, selection=trial.selection, calibration=trial.calibration,
                        bias=trial.bias, make_report=make_report, trial_name=trial.name, progress=False, **extra)
                after = input_fingerprint(trial.video)
                if before != after:
                    raise FishtrackError(f"'{trial.video}' changed while it was being analysed; run the batch again")
                write_done_marker(partial, {
                    **provenance(),
                    "trial": trial.name,
                    "video": trial.video,
                    "input": before,
                    "options": trial.options(),
                    "make_report": bool(make_report),
                    "finished_unix_s": time.time(),
                })
                publish_dir(partial, final)
    except FishtrackError as exc:
        error = _one_line(exc)
    except TrialTimeout:
        error = (f"'{trial.video}': gave up after {float(timeout_s):g} s (the per-trial timeout, --timeout-s); "
                 f"the file may be damaged, or longer than expected")
    except MemoryError:
        error = (f"'{trial.video}': out of memory (the worker's limit is --max-memory-mb); "
                 f"the file may be damaged, or its frames very large")
    except Exception as exc:  # a bug, or a library failing on odd input: one line, details kept
        error = f"'{trial.video}': unexpected {type(exc).__name__}: {_one_line(exc)}"
        tb = traceback.format_exc()
    if error is not None:
        remove_tree(partial)
        error = error.replace(str(partial), str(final))
    messages = []
    for w in caught or []:
        text = _one_line(w.message).replace(str(partial), str(final))
        if text not in messages:
            messages.append(text)
    if len(messages) > MAX_WARNINGS_PER_TRIAL:
        extra = len(messages) - MAX_WARNINGS_PER_TRIAL
        messages = messages[:MAX_WARNINGS_PER_TRIAL] + [f"... and {extra} more warning(s)"]
    return TrialResult(
        name=trial.name, video=trial.video, status="failed" if error else "done", error=error,
        warnings=messages, elapsed_s=time.perf_counter() - started,
        trial_dir=None if error else str(final), traceback=tb, workers=int(workers), resumed=resumed,
    )


def _resumable_dir(partial: Path, trial: Trial, workers: int, *, default: bool) -> tuple[bool, int]:
    """Empty `partial` for the trial, but for a tracking checkpoint the default analysis
    (`default`) can go on from: same video and options. Returns (a checkpoint is kept, the
    workers to run with: a checkpoint of a run in chunks needs its own number of them)."""
    checkpoint_dir = partial / CHECKPOINT_DIR
    if not default or not checkpoint_dir.is_dir():
        fresh_dir(partial)
        return False, workers
    try:
        checkpoint = track_checkpoint(trial.video, partial, selection=trial.selection, config=TrackConfig(),
                                      field=trial.calibration.field)
        layout = checkpoint.saved_layout()
        kept = checkpoint.saved_key() is not None
    except FishtrackError:  # another video or other options, or unreadable: start again
        kept = False
    if not kept:
        fresh_dir(partial)
        return False, workers
    for path in partial.iterdir():
        if path.name != CHECKPOINT_DIR:
            remove_tree(path)
    os.utime(partial)  # not idle: the folder of a trial at work (`_idle_s`)
    return True, len(layout["chunks"]) if layout is not None else workers


# == many trials ==================================================================================
def default_memory_limit_mb(workers: int) -> float | None:
    """80 % of the machine's memory shared among `workers`, at least 2 GB (None when unknown)."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None
    return max(2048.0, 0.8 * total / 2**20 / max(1, workers))


#: Imported once by the fork server, so each new worker starts with them loaded (the
#: stages import lazily; a missing optional module is skipped).
_PRELOAD = ["fishtrack.app.batch", "fishtrack.app.analyze", "fishtrack.points.tracker",
            "fishtrack.kinematics.calibration", "fishtrack.kinematics.analysis", "fishtrack.legacy.script",
            "fishtrack.model.compare"]


def _pool_context(*, analysis: bool = True, report: bool = True):
    """Workers are forked from a clean server process (safe with threads, unlike plain fork).

    The server (started once per process) preloads the stages when the real analysis
    runs, and matplotlib's report too when reports are made.
    """
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if ctx.get_start_method() == "forkserver":
        preload = _PRELOAD if analysis else _PRELOAD[:1]
        ctx.set_forkserver_preload(preload + ["fishtrack.report.html"] if analysis and report else preload)
    return ctx


def _died(trial: Trial) -> TrialResult:
    return TrialResult(
        name=trial.name, video=trial.video, status="failed",
        error=(f"'{trial.video}': the worker process died while analysing it (a crash in the decoder, "
               f"the memory limit, or the hard timeout)"),
    )


def _stuck(trial: Trial, timeout_s: float) -> TrialResult:
    return TrialResult(
        name=trial.name, video=trial.video, status="failed",
        error=(f"'{trial.video}': gave up after {float(timeout_s):g} s (the per-trial timeout, --timeout-s); "
               f"it was stuck inside the decoder, so its worker process was stopped; the file may be damaged"),
    )


def _idle_s(folder: Path) -> float:
    """Seconds since anything in `folder` last changed (inf when it does not exist)."""
    try:
        newest = max([folder.stat().st_mtime] + [p.stat().st_mtime for p in folder.rglob("*")])
    except OSError:
        return math.inf
    return time.time() - newest


@contextlib.contextmanager
def _pool(ctx, n, memory_limit_mb):
    """A process pool that, when the batch is interrupted (Ctrl-C) or fails, stops at once:
    queued trials are cancelled and running workers terminated (their hidden
    ``.partial`` folders are redone by the next run)."""
    executor = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_pool_worker,
                                   initargs=(memory_limit_mb,))
    try:
        yield executor
    except BaseException:
        processes = list((getattr(executor, "_processes", None) or {}).values())  # shutdown forgets them
        executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        raise
    else:
        executor.shutdown(wait=True)


# == spare processes for long trials ==============================================================
#: A trial's fixed work (start-up, background pass, fits, files, report) in frames of
#: one-process analysis: 1,273 measured by benchmarks/bench_batch.py --only-chunk (320x240,
#: 3.5 ms a frame of full analysis, compiled tracker).
TRIAL_OVERHEAD_FRAMES = 1300
#: What chunking adds to a trial's wall time (the chunk pool's start, later chunks decoding
#: their way to their seams, the warm-up frames), in the same frames. The same run's fit
#: gave 416, but a 600-frame trial alone measured 1.19x faster with 2 chunks, which 416
#: would refuse; 200 keeps that (and the mixed batch's choice of one process per trial).
CHUNK_OVERHEAD_FRAMES = 200
#: Seconds the probe may spend opening one video before it is given up (then twice that
#: for a decoder stuck in C code, and no trial is chunked).
PROBE_TIMEOUT_S = 10.0


def accepts_workers(analyze) -> bool:
    """Whether `analyze` (None: the default analysis) takes a ``workers`` parameter."""
    if analyze is None:
        return True
    try:
        return "workers" in inspect.signature(analyze).parameters
    except (TypeError, ValueError):
        return False


def trial_time_frames(n_frames: int | None, k: int = 1) -> float:
    """A trial's estimated wall time with `k` processes, in frames of one-process tracking."""
    n = n_frames or 0
    return TRIAL_OVERHEAD_FRAMES + n / k + (CHUNK_OVERHEAD_FRAMES if k > 1 else 0)


def max_chunks(n_frames: int | None) -> int:
    """The most processes the tracker splits `n_frames` selected frames into (1: it does not)."""
    return max(1, (n_frames or 0) // parallel.MIN_CHUNK_FRAMES)


def estimated_finish_frames(n_frames: int | None, k: int, *, waiting, workers: int) -> float:
    """When the batch would finish (frames of one-process tracking) if a trial took `k` processes now.

    List scheduling: the trial holds `k` of the `workers` processes for its whole time;
    each `waiting` trial, in order, takes the process that is free first (processes busy
    with running trials count as free: their remaining time is not known).
    """
    own = trial_time_frames(n_frames, k)
    free_at = [0.0] * (workers - k) + [own] * k
    for m in waiting:
        heapq.heapreplace(free_at, free_at[0] + trial_time_frames(m))
    return max(free_at)


def plan_trial_workers(n_frames: int | None, *, free: int, waiting=(), workers: int) -> int:
    """Processes for a trial about to start: the k whose `estimated_finish_frames` is earliest.

    Parameters
    ----------
    n_frames : int or None
        The trial's selected frames (the container's count); None when unknown (1).
    free : int
        Pool processes not in use now; k never exceeds it.
    waiting : sequence of int or None
        Selected frames of the trials still waiting to start after this one.
    workers : int
        The batch's processes (``--workers``).

    Returns
    -------
    int
        At least 1 and at most `max_chunks`; ties go to fewer processes.
    """
    most = min(int(free), max_chunks(n_frames))
    if n_frames is None or most < 2:
        return 1
    waiting = list(waiting)
    if sum(trial_time_frames(m) for m in waiting) >= (workers - 1) * trial_time_frames(n_frames):
        return 1  # enough other work to keep every other process busy for as long as this trial lasts
    return min(range(1, most + 1),
               key=lambda k: (estimated_finish_frames(n_frames, k, waiting=waiting, workers=workers), k))


def _selected_frames(trial: Trial) -> int | None:
    """The trial's selected frames by the container's count (only the first frame decoded); None if unknown."""
    sel = trial.selection
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with open_video(trial.video, fps=sel.fps, field=trial.calibration.field) as video:
                n = video.info(exact=False).n_frames
    except Exception:  # noqa: BLE001 - the trial itself reports what is wrong with the file
        return None
    start, step = int(sel.start or 0), int(sel.step or 1)
    end = n - 1 if sel.end is None else min(int(sel.end), n - 1)
    return (end - start) // step + 1 if n > 0 and end >= start else 0


def _probe_trials(trials) -> list:
    """`_selected_frames` of every trial, each under a deadline (run in a pool worker)."""
    counts = []
    for trial in trials:
        try:
            with _deadline(PROBE_TIMEOUT_S, PROBE_TIMEOUT_S):
                counts.append(_selected_frames(trial))
        except TrialTimeout:
            counts.append(None)
    return counts


def _estimate_frames(trials, ctx, memory_limit_mb) -> list:
    """Selected frames of each trial, probed in a worker process so that no file can crash the batch."""
    try:
        with _pool(ctx, 1, memory_limit_mb) as executor:
            return executor.submit(_probe_trials, list(trials)).result()
    except BrokenProcessPool:
        return [None] * len(trials)


def _run_pool(queue, out_dir, *, ctx, workers, memory_limit_mb, kwargs, chunk, on_result) -> list:
    """Start the queued ``(trial, n_frames)`` in order while at most `workers` processes are in use.

    Takes the started trials off `queue`. Returns the trials lost with a worker that
    died (the pool is broken then, and no more trials are started on it).
    """
    lost, running, broken = [], {}, False
    with _pool(ctx, min(workers, len(queue)), memory_limit_mb) as executor:
        while running or (queue and not broken):
            busy = sum(k for _, k in running.values())
            while queue and not broken and busy < workers:
                trial, n_frames = queue[0]
                k = plan_trial_workers(n_frames, free=workers - busy, waiting=[m for _, m in queue[1:]],
                                       workers=workers) if chunk else 1
                try:
                    future = executor.submit(run_trial, trial, str(out_dir), workers=k, **kwargs)
                except BrokenProcessPool:
                    broken = True
                    break
                queue.pop(0)
                running[future] = (trial, k)
                busy += k
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                trial, _k = running.pop(future)
                try:
                    on_result(future.result())
                except BrokenProcessPool:
                    lost.append(trial)
                    broken = True
    return lost


def _run_local(trials, out_dir, *, workers, timeout_s, memory_limit_mb, analyze, make_report, on_result,
               hard_grace_s):
    ctx = _pool_context(analysis=analyze is None, report=make_report)
    kwargs = dict(timeout_s=timeout_s, analyze=analyze, make_report=make_report, hard_grace_s=hard_grace_s)
    chunk = workers > 1 and accepts_workers(analyze)
    n_frames = _estimate_frames(trials, ctx, memory_limit_mb) if chunk else [None] * len(trials)
    queue = list(zip(trials, n_frames))
    if chunk:
        queue.sort(key=lambda item: -(item[1] or 0))  # longest first: the long ones never start last
    suspects = []
    while queue:
        before = len(queue)
        suspects += _run_pool(queue, out_dir, ctx=ctx, workers=workers, memory_limit_mb=memory_limit_mb,
                              kwargs=kwargs, chunk=chunk, on_result=on_result)
        if len(queue) == before:  # the pool could not start a single trial
            suspects.append(queue.pop(0)[0])
    # A worker died: every trial in flight in that pool was lost with it (the ones not yet
    # started went on in a fresh pool). A trial whose .partial folder has been idle longer
    # than the deadline was the one stuck in C code (the watchdog stopped it): it fails
    # now, without a second wait. The others are rerun one at a time, each in a fresh
    # one-process pool, so only a trial that kills its worker fails.
    for trial in suspects:
        partial = Path(out_dir) / f".{trial.name}.partial"
        if timeout_s and partial.exists() and _idle_s(partial) >= timeout_s:
            remove_tree(partial)
            on_result(_stuck(trial, timeout_s))
            continue
        with _pool(ctx, 1, memory_limit_mb) as executor:
            future = executor.submit(run_trial, trial, str(out_dir), **kwargs)
            try:
                result = future.result()
            except BrokenProcessPool:
                remove_tree(Path(out_dir) / f".{trial.name}.partial")
                result = _died(trial)
        on_result(result)


def _run_dask(trials, out_dir, *, scheduler, timeout_s, analyze, make_report, on_result, connect_timeout_s=20.0):
    try:  # the optional extra fishtrack[dask]
        from distributed import Client
        from distributed import as_completed as dask_as_completed
    except ImportError:
        raise UsageError(
            '--scheduler needs Dask distributed, which is not installed; run: pip install "fishtrack[dask]"'
        ) from None
    if not re.match(r"^[a-z]+://", str(scheduler)):
        raise UsageError(f"--scheduler expected an address such as tcp://HOST:8786, but got {scheduler!r}")
    try:
        client = Client(scheduler, timeout=connect_timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"cannot connect to the Dask scheduler at '{scheduler}': {_one_line(exc)}") from None
    with client:
        token = f"{os.getpid()}-{time.time_ns()}"
        futures = {}
        for trial in trials:
            future = client.submit(run_trial, trial, str(out_dir), timeout_s=timeout_s, analyze=analyze,
                                   make_report=make_report, key=f"fishtrack-trial-{trial.name}-{token}",
                                   pure=False, retries=0)
            futures[future.key] = (future, trial)
        for future in dask_as_completed([f for f, _ in futures.values()]):
            trial = futures[future.key][1]
            try:
                result = future.result()
            except Exception as exc:  # KilledWorker, CommClosedError, ...: the trial failed, not the batch
                remove_tree(Path(out_dir) / f".{trial.name}.partial")
                result = TrialResult(name=trial.name, video=trial.video, status="failed",
                                     error=f"'{trial.video}': the Dask task failed ({type(exc).__name__}: "
                                           f"{_one_line(exc)})")
            on_result(result)


def run_trials(trials, out_dir, *, workers: int = 1, scheduler: str | None = None, force: bool = False,
               timeout_s: float | None = DEFAULT_TIMEOUT_S, memory_limit_mb: float | None = None,
               progress: bool = False, analyze=None, make_report: bool = True,
               hard_grace_s: float = HARD_TIMEOUT_GRACE_S) -> list[TrialResult]:
    """Run `run_trial` for every trial: skipped when up to date, else on the pool or cluster.

    Parameters
    ----------
    trials : list of Trial
    out_dir : str or Path
    workers : int
        Local worker processes (ignored with `scheduler`).
    scheduler : str, optional
        A Dask scheduler address (``tcp://HOST:PORT``); workers must see `out_dir` and the
        videos on the same paths.
    force : bool
        Redo trials whose outputs are complete and up to date.
    timeout_s : float or None
        Per-trial deadline, seconds.
    memory_limit_mb : float or None
        Address-space limit of each local worker, MB (None: `default_memory_limit_mb`;
        0: none).
    progress : bool
        A tqdm bar over trials and one status line per trial (on a terminal).
    analyze : callable, optional
        See `run_trial`.
    make_report, hard_grace_s
        See `run_trial`.

    Returns
    -------
    list of TrialResult, in the order of `trials`.

    Raises
    ------
    OutputError
        When `out_dir` cannot be created, or another batch is writing into it.
    UsageError
        For bad `workers`, `timeout_s` or `scheduler`.
    """
    if int(workers) != workers or workers < 1:
        raise UsageError(f"--workers must be a whole number >= 1, but got {workers}")
    if timeout_s is not None and (not math.isfinite(timeout_s) or timeout_s < 0):
        raise UsageError(f"--timeout-s must be >= 0 seconds (0: none), but got {timeout_s}")
    if scheduler and not re.match(r"^[a-z]+://", str(scheduler)):
        raise UsageError(f"--scheduler expected an address such as tcp://HOST:8786, but got {scheduler!r}")
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create '{out_dir}': {exc.strerror or exc}") from exc
    if memory_limit_mb is None:
        memory_limit_mb = default_memory_limit_mb(workers)
    with batch_lock(out_dir):
        return _run_trials_locked(trials, out_dir, workers=workers, scheduler=scheduler, force=force,
                                  timeout_s=timeout_s, memory_limit_mb=memory_limit_mb, progress=progress,
                                  analyze=analyze, make_report=make_report, hard_grace_s=hard_grace_s)


def _run_trials_locked(trials, out_dir, *, workers, scheduler, force, timeout_s, memory_limit_mb, progress,
                       analyze, make_report, hard_grace_s):
    results: dict[str, TrialResult] = {}
    todo = []
    for trial in trials:
        up_to_date, _reason = check_up_to_date(trial, out_dir, make_report=make_report)
        if up_to_date and not force:
            results[trial.name] = TrialResult(name=trial.name, video=trial.video, status="skipped",
                                              trial_dir=str(out_dir / trial.name), elapsed_s=0.0)
        else:
            todo.append(trial)

    bar = tqdm(total=len(trials), unit="trial", desc="trials", disable=not progress, leave=True)
    try:
        for name in results:
            bar.update(1)
            if progress:
                bar.write(f"{name}: skipped (complete and up to date; --force redoes it)")

        def on_result(result: TrialResult):
            results[result.name] = result
            bar.update(1)
            if progress:
                if result.status == "failed":
                    bar.write(f"{result.name}: FAILED: {result.error}")
                else:
                    extra = f", {len(result.warnings)} warning(s)" if result.warnings else ""
                    extra += ", resumed from its checkpoint" if result.resumed else ""
                    bar.write(f"{result.name}: done in {result.elapsed_s:.1f} s{extra}")

        if todo:
            if scheduler:
                _run_dask(todo, out_dir, scheduler=scheduler, timeout_s=timeout_s, analyze=analyze,
                          make_report=make_report, on_result=on_result)
            else:
                _run_local(todo, out_dir, workers=workers, timeout_s=timeout_s, memory_limit_mb=memory_limit_mb,
                           analyze=analyze, make_report=make_report, on_result=on_result,
                           hard_grace_s=hard_grace_s)
    finally:
        bar.close()
    return [results[t.name] for t in trials if t.name in results]


# == the commands: batch, report =================================================================
def run_batch(videos, *, out_dir, workers: int = 1, scheduler=None, manifest=None, force=False,
              selection: SelectionConfig = SelectionConfig(), calibration: CalibrationConfig = CalibrationConfig(),
              progress: bool = False, timeout_s: float | None = None, memory_limit_mb: float | None = None,
              make_report: bool = True, _analyze=None) -> int:
    """Analyse every trial into ``out_dir/<trial>/`` as `run_analyze` does; return the number that failed.

    Trials come from `videos` and / or the `manifest` (CSV or TOML, see
    `fishtrack.app.manifest`), which sets per-trial start, end, step, fps, bias and body
    width over `selection` / `calibration`. Trials run in `workers` local processes, or
    on the Dask cluster at `scheduler`; complete, up-to-date trials are skipped unless
    `force`. Writes ``out_dir/batch.json`` (every trial's status, time and warnings),
    ``out_dir/failures.json`` (failed trials with their one-line errors) and the
    multi-trial ``out_dir/summary.html`` (+ ``summary.csv``). Each trial's warnings are
    re-issued as ``"trial 'NAME': ..."``, each failure (without `progress`, whose status
    lines show it) as ``"trial 'NAME' failed: ..."``, then one count of the failures.
    `_analyze` replaces `run_analyze` (tests).
    """
    entries = read_manifest(manifest) if manifest else []
    trials = plan_trials(videos, manifest=entries, selection=selection, calibration=calibration)
    results = run_trials(
        trials, out_dir, workers=workers, scheduler=scheduler, force=force,
        timeout_s=DEFAULT_TIMEOUT_S if timeout_s is None else timeout_s,
        memory_limit_mb=memory_limit_mb, progress=progress, analyze=_analyze, make_report=make_report,
    )
    out_dir = Path(out_dir)
    for result in results:
        for message in result.warnings:
            warnings.warn(f"trial '{result.name}': {message}")
    failed = [r for r in results if r.status == "failed"]
    if not progress:  # (on a terminal the status lines said it already)
        for result in failed:
            warnings.warn(f"trial '{result.name}' failed: {result.error}")
    write_json({"fishtrack_batch": 1, "trials": [r.to_dict() for r in results]}, out_dir / "batch.json")
    write_json([{"trial": r.name, "video": r.video, "error": r.error} for r in failed], out_dir / "failures.json")
    ok_dirs = [r.trial_dir for r in results if r.status != "failed"]
    try:
        write_summary_report(ok_dirs, out_dir / "summary.html", failures=[(r.name, r.error) for r in failed])
    except FishtrackError as exc:
        warnings.warn(f"could not write the summary report '{out_dir / 'summary.html'}': {exc}")
        return len(failed) + 1
    if failed:
        warnings.warn(f"{len(failed)} of {len(results)} trials failed; they are listed in "
                      f"'{out_dir / 'failures.json'}' and '{out_dir / 'summary.html'}'")
    return len(failed)


def run_report(trial_dirs, *, out, failures=None) -> Path:
    """Multi-trial summary: ``out`` (HTML), its table as CSV beside it, the trajectories figure.

    Trial folders with an ``error.txt`` (or no ``summary.json``) are listed as failed;
    `failures` adds ``(name, message)`` pairs (e.g. from a batch run).
    """
    return write_summary_report(trial_dirs, out, failures=failures)
