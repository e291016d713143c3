"""The picker's local HTTP server: frames out, points in, every change saved at once.

Security: it listens on 127.0.0.1 only. Every request must carry the session's random
token (``?token=`` or the ``X-Fishtrack-Token`` header), else 403, so other local users
and web pages can neither read frames nor write points; the ``Host`` header must name
127.0.0.1 or localhost (against DNS rebinding) and a POST's ``Origin``, when sent, must
be this server.

Saving: each ``POST /api/record`` replaces one frame's record and rewrites the whole
points file atomically (temporary file, fsync, rename: `fishtrack.io.tables`) before it
answers, so a killed server loses at most the request in flight. The page keeps unsent
changes in the browser's localStorage and re-sends them until the server confirms.

Endpoints (all need the token)::

    GET  /                      the page
    GET  /static/<file>         picker.js, picker.css
    GET  /api/session           video, frame size, selection, slots, views
    GET  /api/state             all records, progress, auto quality per frame
    GET  /api/frame/<F>?view=   PNG of frame F: raw | edges (LoG, the 2007 display) | background
    GET  /api/assist/<F>        auto proposal and linear prediction for frame F
    POST /api/record            {"frame": F, "record": {...}} -> saved record + progress
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import secrets
import socket
import threading
import time
import warnings
from collections import OrderedDict
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

from fishtrack import __version__
from fishtrack.config import SelectionConfig
from fishtrack.errors import FishtrackError, OutputError, PointsError
from fishtrack.io.tables import read_json, read_points_csv, write_json, write_points_csv
from fishtrack.picker.state import (
    SLOT_LABELS,
    SLOTS,
    FrameRecord,
    PickState,
    check_identity,
    session_identity,
    width_points_from,
)
from fishtrack.points.segment import estimate_background
from fishtrack.points.tracker import detect_points
from fishtrack.schema import LOW_QUALITY  # the report's low-quality line too
from fishtrack.video.reader import open_video, rgb_to_gray, select_frames
from fishtrack.video.sampling import spread_items

VIEWS = ("raw", "edges", "background")
_STATIC = {"picker.js": "text/javascript; charset=utf-8", "picker.css": "text/css; charset=utf-8"}
_MAX_BODY_BYTES = 64 * 1024
_N_BACKGROUND_SAMPLES = 15
#: a page that has sent nothing (not even its heartbeat, every 3 s) for this long has been
#: closed: another tab may then take the session over
TAB_TIMEOUT_S = 10.0


class OtherTabError(FishtrackError):
    """The session is being edited in another tab of the picker (HTTP 409)."""


class _TabOwner:
    """Which tab (page) may edit: the first to ask, until it falls silent for `TAB_TIMEOUT_S`.

    Pages name themselves with ``X-Fishtrack-Client`` (an id kept for the tab's life, reloads
    included). Two tabs editing one points file would each show a different file and
    overwrite each other's frames; so a second tab is refused, read-only, while the first
    is open, and takes over once it has been closed. Requests without the header (scripts)
    are not pages and are not refused.
    """

    def __init__(self, timeout_s: float = TAB_TIMEOUT_S):
        self.timeout_s = timeout_s
        self.client: str | None = None
        self.seen = -math.inf
        self._lock = threading.Lock()

    def claim(self, client: str | None) -> None:
        if not client:
            return
        with self._lock:
            now = time.monotonic()
            if self.client not in (None, client) and now - self.seen < self.timeout_s:
                raise OtherTabError("this points file is open in another picker tab; this tab is read-only. "
                                    "Close the other tab (this one can take over "
                                    f"{self.timeout_s:g} s later: reload it) or work there")
            self.client, self.seen = client, now


def lock_path(points_path) -> Path:
    """``points.csv`` -> ``points.pick.lock``: held while a session has the file open."""
    return Path(points_path).with_suffix(".pick.lock")


def _alive(owner: dict) -> bool:
    """Whether the lock's owner still runs (on another host: assume it does)."""
    pid = owner.get("pid")
    if not isinstance(pid, int):
        return False
    if owner.get("host") != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sidecar_path(points_path) -> Path:
    """``points.csv`` -> ``points.pick.json``: what video and selection the points belong to."""
    return Path(points_path).with_suffix(".pick.json")


class FrameSource:
    """Decoded frames by index, with a small LRU cache; thread-safe.

    `fishtrack.video.reader.Video` decodes in order from the start (frame-accurate), so
    stepping back re-decodes; the cache makes back-and-forth stepping cheap.
    """

    def __init__(self, video_path, *, fps=None, cache_size: int = 24):
        self._video = open_video(video_path, fps=fps)
        self._lock = threading.Lock()
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = cache_size

    @property
    def video(self):
        """The open `fishtrack.video.reader.Video` the frames are decoded from."""
        return self._video

    def get(self, frame_idx: int) -> np.ndarray:
        """Frame `frame_idx` as `Video.read_frame` gives it, from the cache when it holds it."""
        with self._lock:
            if frame_idx in self._cache:
                self._cache.move_to_end(frame_idx)
                return self._cache[frame_idx]
            frame = self._video.read_frame(frame_idx)
            self._cache[frame_idx] = frame
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
            return frame

    def close(self):
        """Close the video."""
        with self._lock:
            self._video.close()


def background_view(frame: np.ndarray, background: np.ndarray) -> np.ndarray:
    """|frame - background| as gray, stretched so the strongest 0.1 % is white (uint8)."""
    diff = np.abs(rgb_to_gray(frame).astype(np.int16) - rgb_to_gray(background).astype(np.int16))
    top = max(float(np.percentile(diff, 99.9)), 8.0)
    return np.clip(diff * (255.0 / top), 0, 255).astype(np.uint8)


def _encode_png(image: np.ndarray) -> bytes:
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
    if image.dtype != np.uint8:  # 16-bit frames: stretched for display (clicks are coordinates only)
        lo, hi = np.percentile(image, (0.5, 99.5))
        image = np.clip((image.astype(np.float64) - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255).astype(np.uint8)
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise OutputError("could not encode a frame as PNG")
    return data.tobytes()


class PickSession:
    """One picking session: a video, a frame selection, a points file and its state.

    Opening refuses (PointsError) a points file from another video or selection, and
    writes the points file and its sidecar at once, so an unwritable place fails now,
    not after the first click.
    """

    def __init__(self, video_path, points_path, *, selection: SelectionConfig = SelectionConfig()):
        self.video_path = Path(video_path)
        self.points_path = Path(points_path)
        self.selection = selection
        self._locked = False
        self._auto_thread: threading.Thread | None = None
        self._auto_stop = threading.Event()
        self.frames_source = FrameSource(video_path, fps=selection.fps)
        try:
            self._open(video_path, selection)
        except BaseException:
            self.close()
            raise

    def _open(self, video_path, selection):
        video = self.frames_source.video
        info = video.info(exact=True)
        self.info = info
        frames = list(select_frames(info.n_frames, start=selection.start, end=selection.end,
                                    step=selection.step, source=str(video_path)))
        if not math.isfinite(info.fps):
            warnings.warn(f"'{video_path}' has no frame rate; time_s will be empty; give the frame rate (fps)")
        self.state = PickState(frames, width=info.width, height=info.height, fps=info.fps)
        self.identity = session_identity(video_name=self.video_path.name, n_frames=info.n_frames,
                                         width=info.width, height=info.height, frames=frames)
        self.lock = threading.RLock()
        self._take_lock()
        self._load_existing()
        self._write_sidecar()
        self.save()
        # assistance, filled lazily by background threads
        self.auto: dict[int, FrameRecord] = {}
        self.auto_status = "not started"
        self._background: np.ndarray | None = None
        self._background_lock = threading.Lock()
        self._png_cache: OrderedDict[tuple, bytes] = OrderedDict()
        self.tab = _TabOwner()
        self.points_id = hashlib.sha256(str(self.points_path.resolve()).encode()).hexdigest()[:16]

    # -- files --------------------------------------------------------------------
    def _take_lock(self):
        """One session per points file: two servers writing one file would lose clicks.

        ``<points>.pick.lock`` holds the owner's pid and host; a lock whose process is gone
        (a killed server) is taken over.
        """
        path = lock_path(self.points_path)
        me = {"pid": os.getpid(), "host": socket.gethostname()}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot write '{path}': {exc.strerror or exc}") from None
        for _ in range(2):
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                try:
                    owner = json.loads(path.read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    owner = {}
                if _alive(owner):
                    raise PointsError(
                        f"'{self.points_path}' is open in another fishtrack pick (pid {owner.get('pid')} on "
                        f"{owner.get('host')}); close that one first, or delete '{path}' if it is gone"
                    ) from None
                path.unlink(missing_ok=True)  # stale: its server was killed
                continue
            except OSError as exc:
                raise OutputError(f"cannot write '{path}': {exc.strerror or exc}") from None
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(me, f)
            self._locked = True
            return
        raise PointsError(f"could not take the lock '{path}'; another session keeps creating it")

    def _load_existing(self):
        sidecar = sidecar_path(self.points_path)
        if not self.points_path.exists():
            return
        if sidecar.exists():
            stored = read_json(sidecar)
            check_identity(stored.get("identity", {}), self.identity, points_path=self.points_path)
        df = read_points_csv(self.points_path)
        self.state.load_points_df(df, path=self.points_path)

    def _write_sidecar(self):
        write_json({"fishtrack_version": __version__, "identity": self.identity,
                    "video_path": str(self.video_path), "fps": self.info.fps,
                    "points_file": self.points_path.name}, sidecar_path(self.points_path))

    def save(self):
        """Write the points file atomically (temporary file + rename)."""
        with self.lock:
            write_points_csv(self.state.to_points_df(), self.points_path)

    def close(self):
        """Stop the proposal thread, close the video and release the points file's lock."""
        # Stop and join the proposal thread before the decoders go away: a daemon thread
        # left inside OpenCV at interpreter exit aborts the process (std::terminate).
        self._auto_stop.set()
        if self._auto_thread is not None:
            self._auto_thread.join(timeout=30)
        self.frames_source.close()
        if self._locked:
            lock_path(self.points_path).unlink(missing_ok=True)
            self._locked = False

    # -- JSON views -------------------------------------------------------------------
    def session_json(self) -> dict:
        """What the page needs to start (served at ``GET /api/session``): video size, frames, slots, views."""
        return {
            "video_name": self.video_path.name, "n_frames": self.info.n_frames,
            "width": self.info.width, "height": self.info.height,
            "fps": self.info.fps if math.isfinite(self.info.fps) else None,
            "frames": list(self.state.frames), "slots": list(SLOTS), "slot_labels": SLOT_LABELS,
            "views": list(VIEWS), "points_file": str(self.points_path), "points_id": self.points_id,
            "low_quality": LOW_QUALITY, "version": __version__,
        }

    def state_json(self) -> dict:
        """The points, progress and proposals so far (served at ``GET /api/state``)."""
        with self.lock:
            done, total = self.state.progress()
            return {
                "records": {str(f): r.to_json() for f, r in self.state.records.items()},
                "done": done, "total": total,
                "auto_quality": {str(f): r.quality for f, r in self.auto.items() if math.isfinite(r.quality)},
                "auto": {str(f): r.to_json() for f, r in self.auto.items() if not r.is_empty},
                "auto_status": self.auto_status,
            }

    def assist_json(self, frame: int) -> dict:
        """The automatic and predicted points of `frame` (served at ``GET /api/assist/<frame>``)."""
        with self.lock:
            self.state.record(frame)  # checks the frame is selected
            auto = self.auto.get(frame)
            predicted = self.state.predict(frame)
            return {"frame": frame, "auto": auto.to_json() if auto else None,
                    "predicted": predicted.to_json() if predicted else None,
                    "auto_status": self.auto_status}

    def set_record(self, frame, data) -> dict:
        """Store the page's record of `frame` and save the file (served at ``POST /api/record``)."""
        record = FrameRecord.from_json(data, what=f"frame {frame}")
        with self.lock:
            changed = self.state.set_record(frame, record)
            if changed:
                try:
                    self.save()
                except OutputError:
                    self.state.revert_last()  # memory stays what the file holds; the page retries
                    raise
            done, total = self.state.progress()
            return {"ok": True, "changed": changed, "frame": int(frame),
                    "record": self.state.record(frame).to_json(), "done": done, "total": total}

    # -- images ----------------------------------------------------------------------
    def frame_png(self, frame: int, view: str) -> bytes:
        """Frame `frame` in `view` as PNG bytes, cached (served at ``GET /api/frame/<frame>?view=``)."""
        self.state.record(frame)  # checks the frame is selected
        if view not in VIEWS:
            raise PointsError(f"Invalid view '{view}'. Must be one of: {', '.join(VIEWS)}")
        key = (frame, view)
        with self.lock:
            if key in self._png_cache:
                self._png_cache.move_to_end(key)
                return self._png_cache[key]
        rgb = self.frames_source.get(frame)
        if view == "raw":
            image = rgb
        elif view == "edges":
            from fishtrack.legacy.edges import log_edges

            edges, _ = log_edges(rgb_to_gray(rgb))
            image = np.where(edges, 0, 255).astype(np.uint8)  # imshow(~BW1): black edges on white
        else:
            background = self.background()
            if isinstance(background, np.ndarray):
                image = background_view(rgb, background)
            else:  # fishtrack.points.segment's model: foreground strength in intensity levels
                from fishtrack.points.segment import difference_image

                diff = difference_image(rgb, background)
                top = max(float(np.percentile(diff, 99.9)), 8.0 * float(background.noise), 8.0)
                image = np.clip(diff * (255.0 / top), 0, 255).astype(np.uint8)
        data = _encode_png(image)
        with self.lock:
            self._png_cache[key] = data
            while len(self._png_cache) > 96:
                self._png_cache.popitem(last=False)
        return data

    def background(self):
        """Background of the selection from up to 15 frames spread over it (computed once).

        `fishtrack.points.segment.estimate_background`: the tracker's own model, from the
        frames the tracker would sample (`spread_items`), so the view shows what it sees.
        """
        with self._background_lock:
            if self._background is None:
                frames = self.state.frames
                picks = spread_items(frames, _N_BACKGROUND_SAMPLES)
                with open_video(self.video_path, fps=self.selection.fps) as video:
                    samples = [f for _, f in video.iter_frames(picks)]
                self._background = estimate_background(np.stack(samples))
            return self._background

    # -- automatic proposals ---------------------------------------------------------------
    def start_auto(self):
        """Compute auto proposals for the selection in a background thread (once)."""
        with self.lock:
            if self._auto_thread is not None:
                return
            self._auto_thread = threading.Thread(target=self._run_auto, name="picker-auto", daemon=True)
            self.auto_status = "running"
            self._auto_thread.start()

    def _frames_until_stopped(self, frames):
        for item in frames:
            if self._auto_stop.is_set():
                return
            yield item

    def _run_auto(self):
        try:
            # no warnings.catch_warnings here: it is process-wide, not thread-safe
            with open_video(self.video_path, fps=self.selection.fps) as video:
                df = detect_points(self._frames_until_stopped(video.iter_frames(list(self.state.frames))),
                                   fps=self.info.fps)
            if self._auto_stop.is_set():
                return
            auto = {}
            for row in df.itertuples(index=False):
                row = row._asdict()

                def pt(k, row=row):
                    x, y = float(row[f"{k}_x_px"]), float(row[f"{k}_y_px"])
                    return (x, y) if math.isfinite(x) and math.isfinite(y) else None

                head, mid, tail = pt("head"), pt("mid"), pt("tail")
                w1 = w2 = None
                if mid is not None:
                    w1, w2 = width_points_from(mid, float(row["width_px"]), head, tail)
                quality = float(row.get("quality", float("nan")))
                rec = FrameRecord(w1, w2, head, tail, source="auto", quality=quality)
                if not rec.is_empty or math.isfinite(quality):
                    auto[int(row["frame"])] = rec
            with self.lock:
                self.auto = auto
                self.auto_status = "done"
        except Exception as exc:  # the picker works without proposals
            self.auto_status = f"failed ({type(exc).__name__}: {exc})"


class _Handler(BaseHTTPRequestHandler):
    server_version = f"fishtrack-picker/{__version__}"
    protocol_version = "HTTP/1.1"

    # quiet: library code never prints
    def log_message(self, format, *args):
        pass

    @property
    def app(self) -> PickerServer:
        return self.server  # type: ignore[return-value]

    # -- guards -------------------------------------------------------------------
    def _allowed(self, query) -> bool:
        port = self.app.server_address[1]
        host = (self.headers.get("Host") or "").strip().lower()
        if host not in {f"127.0.0.1:{port}", f"localhost:{port}"}:
            return False
        origin = self.headers.get("Origin")
        if origin is not None and origin not in {f"http://127.0.0.1:{port}", f"http://localhost:{port}"}:
            return False
        token = self.headers.get("X-Fishtrack-Token") or (query.get("token") or [""])[0]
        return secrets.compare_digest(token.encode(), self.app.token.encode())

    def _send(self, status, body: bytes, content_type: str, *, cache: bool = False):
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "private, max-age=600" if cache else "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("X-Frame-Options", "DENY")
        self.send_header("Content-Security-Policy",
                         "default-src 'self'; img-src 'self' blob: data:; style-src 'self'; script-src 'self'")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, obj, status=HTTPStatus.OK):
        body = json.dumps(obj, allow_nan=False, default=_json_default).encode()
        self._send(status, body, "application/json")

    def _error(self, status, message: str):
        self._json({"ok": False, "error": message}, status)

    # -- methods ----------------------------------------------------------------------
    def do_GET(self):
        self._dispatch("GET")

    def do_POST(self):
        self._dispatch("POST")

    def _dispatch(self, method):
        url = urlsplit(self.path)
        query = parse_qs(url.query)
        if not self._allowed(query):
            # drain a POST body so the connection stays well-formed
            self.close_connection = True
            self._send(HTTPStatus.FORBIDDEN, b"forbidden: this picker needs the token from its URL\n",
                       "text/plain; charset=utf-8")
            return
        try:
            if url.path.startswith("/api/") and not url.path.startswith("/api/frame/"):
                self.app.session.tab.claim(self.headers.get("X-Fishtrack-Client"))
            if method == "GET":
                self._get(url.path, query)
            else:
                self._post(url.path)
        except OtherTabError as exc:
            self._drain_body()
            self._error(HTTPStatus.CONFLICT, str(exc))
        except OutputError as exc:  # e.g. disk full: not the request's fault, the page keeps it and retries
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, " ".join(str(exc).split()))
        except FishtrackError as exc:
            self._error(HTTPStatus.BAD_REQUEST, " ".join(str(exc).split()))
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:  # a bug: answer it in one line, keep serving
            self.app.last_error = exc
            self.close_connection = True
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {type(exc).__name__}: {exc}")

    def _get(self, path, query):
        session = self.app.session
        if path in ("/", "/index.html"):
            html = _static_text("index.html").replace("__TOKEN__", self.app.token)
            self._send(HTTPStatus.OK, html.encode(), "text/html; charset=utf-8")
        elif path.startswith("/static/") and path[len("/static/"):] in _STATIC:
            name = path[len("/static/"):]
            self._send(HTTPStatus.OK, _static_text(name).encode(), _STATIC[name])
        elif path == "/api/session":
            session.start_auto()
            self._json(session.session_json())
        elif path == "/api/state":
            self._json(session.state_json())
        elif path == "/api/ping":  # the page's heartbeat: it is still open
            self._json({"ok": True})
        elif path.startswith("/api/frame/"):
            frame = _frame_from(path, "/api/frame/")
            view = (query.get("view") or ["raw"])[0]
            self._send(HTTPStatus.OK, session.frame_png(frame, view), "image/png", cache=True)
        elif path.startswith("/api/assist/"):
            self._json(session.assist_json(_frame_from(path, "/api/assist/")))
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no such page: {path}")

    def _drain_body(self):
        """Read a refused POST's body (when small), so the connection stays well-formed."""
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if 0 < length <= _MAX_BODY_BYTES:
            self.rfile.read(length)
        elif length:
            self.close_connection = True

    def _post(self, path):
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            raise PointsError(f"bad Content-Length {self.headers.get('Content-Length')!r}") from None
        if length < 0 or length > _MAX_BODY_BYTES:
            self.close_connection = True
            self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                        f"request of {length} bytes; expected at most {_MAX_BODY_BYTES}")
            return
        raw = self.rfile.read(length) if length else b""
        if path != "/api/record":
            self._error(HTTPStatus.NOT_FOUND, f"no such endpoint: {path}")
            return
        try:
            data = json.loads(raw or b"null")
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PointsError(f"the request is not valid JSON: {exc}") from None
        if not isinstance(data, dict) or "frame" not in data or "record" not in data:
            raise PointsError('expected {"frame": F, "record": {...}}, but got ' + repr(data)[:80])
        frame = data["frame"]
        if not isinstance(frame, int) or isinstance(frame, bool):
            raise PointsError(f"expected a whole frame index, but got {frame!r}")
        self._json(self.app.session.set_record(frame, data["record"]))


def _frame_from(path: str, prefix: str) -> int:
    text = path[len(prefix):].removesuffix(".png")
    if not text.isdigit():
        raise PointsError(f"expected a frame index in the address, but got {text!r}")
    return int(text)


def _json_default(obj):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    raise TypeError(type(obj).__name__)


def _static_text(name: str) -> str:
    return resources.files("fishtrack.picker").joinpath("static", name).read_text(encoding="utf-8")


class PickerServer(ThreadingHTTPServer):
    """The HTTP server of one `PickSession`, bound to 127.0.0.1.

    Use `url` to reach it, `serve` to block until Ctrl-C or `shutdown`, `close` to
    release the port and the video.
    """

    daemon_threads = True
    allow_reuse_address = True
    last_error: Exception | None = None

    def handle_error(self, request, client_address):
        """Dropped connections and the like: remembered, never printed (library code is quiet)."""
        import sys

        self.last_error = sys.exc_info()[1]

    def __init__(self, session: PickSession, *, port: int = 0, token: str | None = None):
        self.session = session
        self.token = token or secrets.token_urlsafe(24)
        self.open_browser = False
        try:
            super().__init__(("127.0.0.1", int(port)), _Handler)
        except OSError as exc:
            raise OutputError(f"cannot listen on 127.0.0.1:{port}: {exc.strerror or exc}") from None

    @property
    def port(self) -> int:
        """The TCP port the server listens on (127.0.0.1)."""
        return self.server_address[1]

    @property
    def url(self) -> str:
        """The page's address, with the session token."""
        return f"http://127.0.0.1:{self.port}/?token={self.token}"

    def serve(self, *, open_browser: bool | None = None):
        """Serve until Ctrl-C (KeyboardInterrupt propagates after a clean close) or `shutdown`.

        Opens the default browser first when `open_browser` (default: the `open_browser`
        attribute, set by `fishtrack.app.pipeline.run_pick`).
        """
        if self.open_browser if open_browser is None else open_browser:
            import webbrowser

            threading.Thread(target=webbrowser.open, args=(self.url,), daemon=True).start()
        try:
            self.serve_forever(poll_interval=0.1)
        finally:
            self.close()

    def close(self):
        """Release the port, then close the session."""
        self.server_close()
        self.session.close()


def preferred_port(points_path) -> int:
    """A port derived from the points file, so a restarted session keeps its browser origin.

    The browser keeps unsent changes per origin (host and port); reusing the port lets a
    reopened page send what a killed server never received.
    """
    digest = hashlib.sha256(str(Path(points_path).resolve()).encode()).digest()
    return 20000 + int.from_bytes(digest[:4], "big") % 10000


def start_picker(video_path, points_path, *, selection: SelectionConfig = SelectionConfig(),
                 port: int = 0) -> PickerServer:
    """Open the session and bind the server (not serving yet); ``port=0`` picks one."""
    session = PickSession(video_path, points_path, selection=selection)
    try:
        try:
            return PickerServer(session, port=port or preferred_port(points_path))
        except OutputError:
            if port:
                raise
            return PickerServer(session, port=0)
    except BaseException:
        session.close()
        raise
