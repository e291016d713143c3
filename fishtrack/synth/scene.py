"""Synthetic top-view videos of a swimming fish, with exact ground truth.

Pure rendering: scenes in, frames and DataFrames out. Writing the video and the truth
files is `fishtrack.app.pipeline.run_synth`'s job.

Geometry
--------
The body is described in its own axis coordinate ``s`` (metres from the snout, 0 at
the snout tip, ``body_length_m`` at the tail tip = the middle of the caudal fin's
trailing edge, i.e. the *fork length* for a forked fin). The midline carries a
travelling wave (Lighthill's small-amplitude form, carangiform envelope)::

    h(s, t) = A(s) * sin(k s - 2 pi f t) + b(s)
    A(s) = L * (c0 + c1 s/L + c2 (s/L)^2),   k = 2 pi / (wavelength_bl * L)
    b(s) = offset_tail * ((s - s_mid)/(L - s_mid))^2 behind the mid, 0 ahead of it
                                             (bias: a steady bend of the tail to one side)

``h`` is positive to the fish's left. The bias offset makes the tail's peak excursion
to the left (H2) differ from the one to the right (H1), as in Table 5.1 of the thesis:
``H2 = A(L) + offset_tail``, ``H1 = A(L) - offset_tail``. A positive bias bends the
tail to the left, the side a counter-clockwise turn needs.

The reference point of the body (``ref_at``, by default the widest cross-section,
i.e. the ``mid`` keypoint) moves along the path; with ``body_follows_path`` the body
axis lies *along* the curved path (follow-the-leader, as a swimming fish does), so every
axis point traces the same curve; otherwise (and always for an explicit trajectory,
whose heading is given) the axis is a straight segment along the heading.

Pixels
------
x to the right, y down, (0, 0) at the centre of the top-left pixel: pixel ``(i, j)``
covers ``[j - 0.5, j + 0.5] x [i - 0.5, i + 0.5]``. World metres follow DESIGN.md::

    x_px = x_m * px_per_m / pixel_aspect,   y_px = -y_m * px_per_m

with ``pixel_aspect`` = pixel width / pixel height (10/11 for NTSC DV). ``px_per_m`` is
therefore the scale along image y. Lengths in `truth_summary` quoted "in px"
(``width_px``, amplitudes) are in units of the pixel height, i.e. after stretching x by
``pixel_aspect``; the per-frame ``width_px`` of `truth` is the cross-section's length in
image pixels. With square pixels both are the plain pixel.

Rendering is anti-aliased: the pixel coverage of the outline polygon is computed exactly
along one axis on ``supersample`` sub-lines per pixel, once by rows and once by columns,
blended by the local edge direction (`polygon_coverage_2d`), so the sub-pixel truth is
meaningful (areas to ~1e-3 px per pixel of outline, no half-pixel bias).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import typing
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fishtrack.errors import OptionError, UsageError
from fishtrack.schema import DEFAULT_BODY_LENGTH_M, DEFAULT_BODY_WIDTH_M, POINT_COLUMNS

PATHS = ("straight", "arc", "s-curve", "arrays")
FINS = ("forked", "truncated", "none")
POLARITIES = ("dark-on-light", "light-on-dark")
BIAS_BENDS = ("behind-mid", "whole-body")
CODECS = ("mjpg", "ffv1", "png", "raw", "mp4v", "xvid")
INTERLACE = ("none", "top-first", "bottom-first")

#: Tail offset per unit bias, as a fraction of the tail amplitude. From Table 5.1 at
#: B = 1.4: H1 = 0.0010 m, H2 = 0.0188 m -> offset / amplitude = 0.0089 / 0.0099 = 0.90,
#: i.e. 0.64 per unit bias.
BIAS_OFFSET_PER_UNIT = 0.64

_DEFAULT_COLOURS = {
    "dark-on-light": ((190, 190, 190), (55, 55, 55)),
    "light-on-dark": ((45, 45, 45), (205, 205, 205)),
}


@dataclass(frozen=True)
class SynthScene:
    """Every option of a synthetic scene. Lengths in metres unless the name says px.

    Frame
        ``width_px, height_px, fps, n_frames, pixel_aspect`` (pixel width / height),
        ``codec`` (used by the writer), ``px_per_m`` (None: fit the whole path into the
        frame with ``margin_px`` to spare).
    Body
        ``body_length_m`` (snout to the middle of the fin's trailing edge),
        ``body_width_m`` (widest cross-section, at ``widest_at`` body lengths from the
        snout), ``peduncle_at`` / ``peduncle_width_frac`` (narrowest point, fraction of
        the width), ``taper_power`` (half-width ``cos(pi/2 v)^p`` from the widest point to
        the peduncle: smaller is plumper), ``fin`` in {'forked', 'truncated', 'none'}, ``fin_span_frac``
        (span / body width), ``fork_depth_bl``, ``fin_alpha`` (opacity of the fin).
    Colour
        ``polarity`` picks default colours; ``background_rgb``, ``fish_rgb``,
        ``fin_rgb`` override them.
    Wave
        ``tail_beat_hz``, ``wavelength_bl``, envelope ``amp_c0/c1/c2`` in body lengths
        (scaled so that A(L) = ``tail_amplitude_m`` when that is set), ``bias``
        (tail offset ``bias * bias_offset_per_unit * A(L)``), or explicit ``h1_m`` and
        ``h2_m`` (both or neither; they override amplitude and bias); ``bias_bend``
        'behind-mid' (default: the bias bends the body behind the mid only, a rigid
        front) or 'whole-body' (the older ``(s/L)^2`` bend), see `_bias_shape`.
    Path
        ``path`` in {'straight', 'arc', 's-curve', 'arrays'}; ``speed_m_per_s``
        (steady), ``ramp_s`` (speed = U tanh(t / ramp_s): from rest), ``still_s`` (fish
        motionless, no beat, before that), ``turn_radius_m`` (arc; > 0 turns
        counter-clockwise), ``s_amplitude_deg`` / ``s_wavelength_m`` (s-curve heading
        oscillation), ``heading0_deg``, ``start_x_px`` / ``start_y_px`` (reference point
        at t = 0; None: centre the path), ``body_follows_path``, ``ref_at``.
        ``flow_speed_m_per_s``: the water of a flow tank, moving against the fish's
        heading (recorded in the truth only: the video shows no water; preset 'flume' is a
        fish holding station against it, its speed through the water is the flow's plus
        its own small drift forward).
        ``path_time_s, path_x_m, path_y_m, path_heading_rad``: an explicit trajectory
        (world frame, y up) of the reference point for ``path='arrays'``;
        ``trajectory`` a CSV path (SIM columns) that `pipeline.run_synth` loads into them;
        without one, preset 'from-model' simulates `fishtrack.model` (``model_params``
        TOML or Appendix A, the scene's ``bias`` or ``h1_m``/``h2_m``, ``heading0_deg``).
    Nuisances
        ``noise_std`` (grey levels), ``gradient`` (relative illumination change across
        the frame) at ``gradient_angle_deg``, ``n_reflections`` static bright blobs of
        ``reflection_radius_px`` / ``reflection_strength``, ``flicker`` (relative s.d. of
        the global gain per frame), ``blur_sigma_px``, ``caustics`` (relative amplitude of
        a moving light pattern, scale ``caustics_scale_px``), ``text`` (burnt-in
        timestamp), ``interlace`` in {'none', 'top-first', 'bottom-first'} (the two
        fields of a frame exposed half a frame apart; NTSC DV is bottom-first),
        ``motion_blur_samples`` (> 1: average that many instants while the shutter is
        open, ``exposure_frac`` of the frame interval centred on the frame time),
        ``n_debris`` static dark (fish-coloured) specks of about
        ``debris_radius_px``, ``wall_px`` a fish-coloured tank wall band along the left
        and bottom edges, ``camera_shift_px`` a sudden shift of the whole view (background
        and fish; the truth follows it) at ``camera_shift_at_s`` (default mid-clip) in
        direction ``camera_shift_angle_deg`` (image coordinates).
        ``glare_px`` a bright glare band along the top edge of the tank (the light
        reflected off the wall and the water's edge), ``glare_strength`` levels at its
        brightest, dimming and brightening by the fraction ``glare_shimmer``; with
        ``glare_s`` > 0 it lasts that long from the start and then fades (0.2 s), so that
        the first frames hold a large bright region along the edge that the clip's
        background has not. ``probe_px`` a thin moving rod (``probe_width_px``
        wide, ``probe_contrast`` of the fish's contrast) reaching up from near the bottom
        edge and sweeping to and fro, a distractor that is no fish (the truth is the
        fish's). ``shadow_px`` the fish's shadow on the tank floor: its silhouette
        offset by that many px in direction ``shadow_angle_deg`` (image coordinates),
        blurred by ``shadow_blur_px`` (Gaussian sigma), taking the fraction
        ``shadow_strength`` of the floor's light (caustics included) where it is whole; it
        follows the fish, under it (the truth is the fish's).
    """

    # frame
    width_px: int = 320
    height_px: int = 240
    fps: float = 30.0
    n_frames: int = 90
    pixel_aspect: float = 1.0
    codec: str = "mjpg"
    px_per_m: float | None = None
    margin_px: float = 10.0
    supersample: int = 4
    # body
    body_length_m: float = DEFAULT_BODY_LENGTH_M
    body_width_m: float = DEFAULT_BODY_WIDTH_M
    widest_at: float = 0.25
    peduncle_at: float = 0.84
    peduncle_width_frac: float = 0.14
    taper_power: float = 2.0
    fin: str = "forked"
    fin_span_frac: float = 0.9
    fork_depth_bl: float = 0.04
    fin_alpha: float = 1.0
    # colour
    polarity: str = "dark-on-light"
    background_rgb: tuple[int, int, int] | None = None
    fish_rgb: tuple[int, int, int] | None = None
    fin_rgb: tuple[int, int, int] | None = None
    # wave
    tail_beat_hz: float = 2.0
    wavelength_bl: float = 2.5
    amp_c0: float = 0.02
    amp_c1: float = -0.08
    amp_c2: float = 0.16
    tail_amplitude_m: float | None = None
    bias: float = 0.0
    bias_offset_per_unit: float = BIAS_OFFSET_PER_UNIT
    h1_m: float | None = None
    h2_m: float | None = None
    bias_bend: str = "behind-mid"
    # path
    path: str = "straight"
    speed_m_per_s: float = 0.12
    ramp_s: float = 0.4
    still_s: float = 0.0
    turn_radius_m: float = 0.35
    s_amplitude_deg: float = 35.0
    s_wavelength_m: float = 0.6
    heading0_deg: float = 15.0
    start_x_px: float | None = None
    start_y_px: float | None = None
    body_follows_path: bool = True
    ref_at: float | None = None
    path_time_s: tuple[float, ...] | None = None
    path_x_m: tuple[float, ...] | None = None
    path_y_m: tuple[float, ...] | None = None
    path_heading_rad: tuple[float, ...] | None = None
    trajectory: str | None = None
    model_params: str | None = None  # 'from-model': a model TOML (default: Appendix A)
    flow_speed_m_per_s: float = 0.0  # water moving against the heading (truth only)
    # nuisances
    noise_std: float = 0.0
    gradient: float = 0.0
    gradient_angle_deg: float = 30.0
    n_reflections: int = 0
    reflection_radius_px: float = 6.0
    reflection_strength: float = 60.0
    flicker: float = 0.0
    blur_sigma_px: float = 0.0
    caustics: float = 0.0
    caustics_scale_px: float = 40.0
    text: bool = False
    interlace: str = "none"
    motion_blur_samples: int = 1
    exposure_frac: float = 0.5
    n_debris: int = 0
    debris_radius_px: float = 3.0
    wall_px: float = 0.0
    camera_shift_px: float = 0.0
    camera_shift_angle_deg: float = 35.0
    camera_shift_at_s: float | None = None
    glare_px: float = 0.0
    glare_strength: float = 90.0
    glare_shimmer: float = 0.6
    glare_s: float = 0.0
    probe_px: float = 0.0
    probe_width_px: float = 2.0
    probe_contrast: float = 0.35
    shadow_px: float = 0.0
    shadow_angle_deg: float = 60.0
    shadow_blur_px: float = 2.0
    shadow_strength: float = 0.45


def every_kth(scene: SynthScene, k: int) -> SynthScene:
    """The scene as every `k`-th frame of it: the same instants (frame j of the result is
    frame ``j * k`` of `scene`, its truth exactly) at ``fps / k``, as stills from one
    camera seconds apart."""
    k = int(k)
    if k < 1:
        raise UsageError(f"every_kth: k must be >= 1, but got {k}")
    keep = dict(fps=scene.fps / k, n_frames=(scene.n_frames - 1) // k + 1)
    if scene.px_per_m is not None and scene.start_x_px is not None and scene.start_y_px is not None:
        return dataclasses.replace(scene, **keep)  # placed independently of the duration
    # the scale and placement fitted to the whole clip, pinned (a shorter clip would fit
    # other ones)
    geo = geometry(scene)
    x_ref, y_ref = _ref_world(scene, geo, np.array([0.0]))  # placed, world metres
    start_x = x_ref[0] * geo.px_per_m / scene.pixel_aspect
    start_y = -y_ref[0] * geo.px_per_m
    return dataclasses.replace(scene, **keep, px_per_m=float(geo.px_per_m), start_x_px=float(start_x),
                               start_y_px=float(start_y))


#: A red robot (~60 px long) in a blue tank of 752 x 480 px with strong moving caustics,
#: filmed at 30 frames/s, swimming about a body length a second on a wide arc (25 s): what
#: the sparse presets keep a few frames of.
_COLOUR_TANK = SynthScene(width_px=752, height_px=480, px_per_m=236.0, n_frames=750, path="arc",
                          start_x_px=424.0, start_y_px=374.0,
                          turn_radius_m=-0.6, heading0_deg=200.0, speed_m_per_s=0.3, background_rgb=(40, 80, 170),
                          fish_rgb=(205, 45, 40), fin="truncated", fin_span_frac=1.1, caustics=0.35, noise_std=2.0)

#: Named scenes. 'straight' (the default) renders in well under a second.
PRESETS: dict[str, SynthScene] = {
    "straight": SynthScene(),
    "arc": SynthScene(path="arc", n_frames=120, turn_radius_m=0.35, heading0_deg=-30.0, fin="truncated"),
    "s-curve": SynthScene(path="s-curve", n_frames=120, heading0_deg=-10.0, s_amplitude_deg=35.0,
                          s_wavelength_m=0.5),
    "colour-robot": SynthScene(path="arc", n_frames=120, turn_radius_m=-0.4, heading0_deg=200.0,
                               background_rgb=(40, 80, 170), fish_rgb=(205, 45, 40), fin="truncated",
                               fin_span_frac=1.1, caustics=0.25, noise_std=2.0),
    "light-on-dark": SynthScene(polarity="light-on-dark", heading0_deg=160.0, fin_alpha=0.6),
    "nuisance": SynthScene(path="arc", n_frames=120, turn_radius_m=0.4, heading0_deg=60.0,
                           noise_std=6.0, gradient=0.35, n_reflections=4, flicker=0.04, text=True,
                           blur_sigma_px=0.7, fin_alpha=0.7, n_debris=4, wall_px=5.0),
    "leaving": SynthScene(px_per_m=500.0, start_x_px=140.0, start_y_px=150.0, heading0_deg=5.0,
                          speed_m_per_s=0.2, ramp_s=0.2, n_frames=110),
    "still": SynthScene(still_s=1.0, n_frames=120),
    "shift": SynthScene(path="arc", n_frames=90, turn_radius_m=0.5, camera_shift_px=3.0, n_debris=3,
                        gradient=0.2),
    "trout": SynthScene(width_px=480, height_px=320, n_frames=90, body_length_m=0.42, widest_at=0.2,
                        peduncle_at=0.86, peduncle_width_frac=0.2, taper_power=1.2, fin_span_frac=0.6,
                        fork_depth_bl=0.03,
                        wavelength_bl=1.2, amp_c0=0.02, amp_c1=-0.06, amp_c2=0.12, tail_beat_hz=3.0,
                        speed_m_per_s=0.15, background_rgb=(235, 235, 235), fish_rgb=(28, 28, 28),
                        n_debris=15, debris_radius_px=1.5, noise_std=3.0, heading0_deg=-5.0),
    "dv": SynthScene(width_px=720, height_px=480, fps=29.97, pixel_aspect=10 / 11, n_frames=90,
                     heading0_deg=40.0, noise_std=2.0, interlace="bottom-first"),
    "from-model": SynthScene(path="arrays", width_px=400, height_px=300, n_frames=300, heading0_deg=0.0),
    # a fish holding station in a flow tank: beats in place against 0.25 m/s of water, drifting
    # forward at 2 mm/s (8 s: 16 beats, 0.016 m, 0.06 body lengths)
    # the held-out robot footage's first failure class: a red robot in a blue tank with strong
    # caustics and a bright shimmering glare band along the top edge, starting beside it
    "glare-band": SynthScene(width_px=376, height_px=240, n_frames=60, fps=15.0, px_per_m=240.0,
                             start_x_px=90.0, start_y_px=78.0, heading0_deg=-10.0, speed_m_per_s=0.25,
                             ramp_s=0.2, background_rgb=(40, 80, 170), fish_rgb=(205, 45, 40), fin="truncated",
                             fin_span_frac=1.1, caustics=0.35, noise_std=2.0, glare_px=45.0, glare_strength=70.0,
                             glare_shimmer=0.2, glare_s=1.2),
    # a faint thin probe sweeping in from the bottom edge beside a dark fish (larva_touch_probe.mov's class)
    "probe": SynthScene(width_px=320, height_px=320, n_frames=75, px_per_m=320.0, start_x_px=70.0,
                        start_y_px=230.0, heading0_deg=20.0, speed_m_per_s=0.15, probe_px=240.0,
                        probe_width_px=12.0, probe_contrast=0.45, noise_std=2.0),
    # the held-out robot footage's third failure class: the robot's own shadow on the tank
    # floor, half a body width beside it (lighter than the robot, of the water's colour,
    # under the caustics), joined to it; the robot turns, so the shadow reaches out at
    # the tail, the side and the snout in turn
    "shadow": SynthScene(width_px=376, height_px=240, n_frames=90, px_per_m=240.0, path="arc", turn_radius_m=0.3,
                         heading0_deg=180.0, start_x_px=230.0, start_y_px=70.0, speed_m_per_s=0.2, ramp_s=0.2,
                         background_rgb=(40, 80, 170), fish_rgb=(205, 45, 40), fin="truncated", fin_span_frac=1.1,
                         caustics=0.35, noise_std=2.0, shadow_px=6.0, shadow_angle_deg=60.0, shadow_blur_px=2.5,
                         shadow_strength=0.6),
    "flume": SynthScene(n_frames=240, speed_m_per_s=0.002, ramp_s=0.0, flow_speed_m_per_s=0.25,
                        heading0_deg=-20.0, noise_std=2.0),
    # stills seconds apart, a short clip and a single still of the colour tank: every 25th
    # frame (30 stills 0.83 s apart, the robot moving about a body length between them),
    # its first 10 frames, its first frame
    "sparse-stills": dataclasses.replace(_COLOUR_TANK, fps=1.2, n_frames=30),  # every_kth(_COLOUR_TANK, 25)
    "short-clip": dataclasses.replace(_COLOUR_TANK, n_frames=10),
    "single-still": dataclasses.replace(_COLOUR_TANK, n_frames=1),
}


# == options ================================================================================
def _field_types() -> dict:
    return typing.get_type_hints(SynthScene)


def _convert(key: str, text: str, typ):
    """Convert a KEY=VALUE option's value string to the dataclass field type (one-line errors)."""
    origin = typing.get_origin(typ)
    args = typing.get_args(typ)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)) and type(None) in args:
        if text.strip().lower() in ("none", "null", ""):
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _convert(key, text, inner)
    try:
        if typ is bool:
            low = text.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if typ is int:
            value = float(text)
            if value != int(value):
                raise ValueError
            return int(value)
        if typ is float:
            return float(text)
        if typ is str:
            return text
        if origin is tuple:
            parts = [p for p in text.replace(";", ",").split(",") if p.strip()]
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(_convert(key, p, args[0]) for p in parts)
            if len(parts) != len(args):
                raise ValueError
            return tuple(_convert(key, p, a) for p, a in zip(parts, args))
    except (ValueError, UsageError):
        pass
    else:
        raise UsageError(f"synth option '{key}': cannot take a value of type {typ}")
    raise UsageError(f"synth option '{key}': expected {_type_name(typ)}, but got {text!r}")


def _type_name(typ) -> str:
    origin = typing.get_origin(typ)
    if origin is tuple:
        args = typing.get_args(typ)
        if len(args) == 2 and args[1] is Ellipsis:
            return "a comma-separated list of numbers"
        return f"{len(args)} comma-separated numbers"
    if typing.get_args(typ) and type(None) in typing.get_args(typ):
        inner = [a for a in typing.get_args(typ) if a is not type(None)][0]
        return f"{_type_name(inner)} or 'none'"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(typ, str(typ))


def parse_options(options, base: SynthScene | None = None) -> SynthScene:
    """Apply ``KEY=VALUE`` strings (``fishtrack synth --set``) to a scene.

    Values are converted to the field's type; an unknown key or a bad value raises
    `UsageError` naming the key and listing the valid ones.
    """
    base = SynthScene() if base is None else base
    types = _field_types()
    changes = {}
    for item in options or ():
        if "=" not in item:
            raise OptionError(f"{{options}} expects KEY=VALUE, but got {item!r}", "options")
        key, value = item.split("=", 1)
        key = key.strip().replace("-", "_")
        if key not in types:
            raise UsageError(f"unknown synth option '{key}'; valid keys: {', '.join(types)}")
        changes[key] = _convert(key, value.strip(), types[key])
    scene = dataclasses.replace(base, **changes)
    validate_scene(scene, need_trajectory=False)
    return scene


def get_preset(name: str) -> SynthScene:
    """The named preset scene; an unknown name raises `UsageError` listing the valid ones."""
    if name not in PRESETS:
        raise UsageError(f"Invalid synth preset '{name}'. Must be one of: {', '.join(PRESETS)}")
    return PRESETS[name]


def _bad_option(scene: SynthScene, key: str, expected: str):
    """Raise `UsageError` naming option `key`, what it expected and the scene's value."""
    raise UsageError(f"synth option '{key}': expected {expected}, but got {getattr(scene, key)!r}")


def _check_value_types(scene: SynthScene) -> None:
    """Every number finite, every str and bool option of its type."""
    for key, typ in _field_types().items():
        v = getattr(scene, key)
        if isinstance(v, bool) or v is None:
            continue
        if isinstance(v, (int, float)) and not math.isfinite(v):
            _bad_option(scene, key, "a finite number")
        if typ in (str, bool) and not isinstance(v, typ):
            _bad_option(scene, key, _type_name(typ))


def _check_signs_and_sizes(scene: SynthScene) -> None:
    """Counts, frame size and scales positive; amounts of noise, clutter and motion >= 0."""
    for key in ("width_px", "height_px", "n_frames"):
        if getattr(scene, key) < 1:
            _bad_option(scene, key, "a positive integer")
    if not 0 < scene.s_wavelength_m:
        _bad_option(scene, "s_wavelength_m", "a positive number")
    if scene.width_px < 16 or scene.height_px < 16:
        raise UsageError(f"synth frame size {scene.width_px}x{scene.height_px}: expected at least 16x16 pixels")
    for key in ("fps", "pixel_aspect", "body_length_m", "body_width_m", "tail_beat_hz", "wavelength_bl",
                "caustics_scale_px", "reflection_radius_px"):
        v = getattr(scene, key)
        if not (np.isfinite(v) and v > 0):
            _bad_option(scene, key, "a positive number")
    for key in ("noise_std", "gradient", "flicker", "blur_sigma_px", "caustics", "ramp_s", "still_s",
                "margin_px", "fork_depth_bl", "speed_m_per_s", "n_reflections", "n_debris", "debris_radius_px",
                "wall_px", "camera_shift_px", "flow_speed_m_per_s", "glare_px", "glare_strength", "glare_s", "probe_px",
                "probe_width_px", "shadow_px", "shadow_blur_px"):
        v = getattr(scene, key)
        if not (np.isfinite(v) and v >= 0):
            _bad_option(scene, key, "a number >= 0")
    if scene.px_per_m is not None and not (np.isfinite(scene.px_per_m) and scene.px_per_m > 0):
        _bad_option(scene, "px_per_m", "a positive number or none")


def _check_ranges(scene: SynthScene) -> None:
    """Sampling, body-shape fractions, fin and exposure options within their ranges."""
    if not 1 <= scene.supersample <= 32:
        _bad_option(scene, "supersample", "an integer in [1, 32]")
    if not 0.05 <= scene.widest_at <= 0.6:
        _bad_option(scene, "widest_at", "a fraction of body length in [0.05, 0.6]")
    if not scene.widest_at + 0.1 <= scene.peduncle_at <= 0.97:
        _bad_option(scene, "peduncle_at",
                    f"a fraction in [widest_at + 0.1, 0.97] = [{scene.widest_at + 0.1:.2f}, 0.97]")
    if not 1 <= scene.motion_blur_samples <= 64:
        _bad_option(scene, "motion_blur_samples", "an integer in [1, 64]")
    if not 0 <= scene.exposure_frac <= 1:
        _bad_option(scene, "exposure_frac", "a fraction of the frame interval in [0, 1]")
    if not 0.25 <= scene.taper_power <= 8:
        _bad_option(scene, "taper_power", "a number in [0.25, 8]")
    if not 0 < scene.peduncle_width_frac < 1:
        _bad_option(scene, "peduncle_width_frac", "a fraction in (0, 1)")
    if not 0 <= scene.fin_span_frac <= 3:
        _bad_option(scene, "fin_span_frac", "a number in [0, 3]")
    if not 0 <= scene.fin_alpha <= 1:
        _bad_option(scene, "fin_alpha", "an opacity in [0, 1]")
    if not 0 <= scene.glare_shimmer <= 1:
        _bad_option(scene, "glare_shimmer", "a fraction in [0, 1]")
    if not 0 <= scene.probe_contrast <= 1:
        _bad_option(scene, "probe_contrast", "a fraction of the fish's contrast in [0, 1]")
    if not 0 <= scene.shadow_strength <= 1:
        _bad_option(scene, "shadow_strength", "a fraction of the floor's light in [0, 1]")
    if scene.ref_at is not None and not 0 <= scene.ref_at <= 1:
        _bad_option(scene, "ref_at", "a fraction of body length in [0, 1] or none")


def _check_choices(scene: SynthScene) -> None:
    """Fin, bias bend, polarity, path, interlace and codec among their named choices."""
    for key, choices in (("fin", FINS), ("bias_bend", BIAS_BENDS), ("polarity", POLARITIES), ("path", PATHS),
                         ("interlace", INTERLACE)):
        if getattr(scene, key) not in choices:
            raise UsageError(f"Invalid synth {key} '{getattr(scene, key)}'. Must be one of: {', '.join(choices)}")
    if scene.codec.lower() not in CODECS:
        raise UsageError(f"Invalid codec '{scene.codec}'. Must be one of: {', '.join(CODECS)}")


def _check_colours(scene: SynthScene) -> None:
    """Background, fish and fin colours: three values in [0, 255] when given."""
    for key in ("background_rgb", "fish_rgb", "fin_rgb"):
        v = getattr(scene, key)
        if v is not None and (len(v) != 3 or any(not 0 <= c <= 255 for c in v)):
            _bad_option(scene, key, "three values in [0, 255] (R,G,B)")


def _check_turn_and_deflections(scene: SynthScene) -> None:
    """The arc's turning radius not tiny; tail deflections h1_m, h2_m both or neither, sum > 0."""
    if scene.path == "arc" and (not np.isfinite(scene.turn_radius_m) or abs(scene.turn_radius_m) < 0.05):
        _bad_option(scene, "turn_radius_m", "a radius with |R| >= 0.05 m (positive: counter-clockwise)")
    if (scene.h1_m is None) != (scene.h2_m is None):
        raise UsageError("synth options 'h1_m' and 'h2_m': expected both or neither, but got only one")
    if scene.h1_m is not None and not (np.isfinite(scene.h1_m) and np.isfinite(scene.h2_m)
                                       and scene.h1_m + scene.h2_m > 0):
        # H1 < 0 is allowed: both extremes left of the path (bias > 1 in the model)
        raise UsageError(f"synth options 'h1_m', 'h2_m': expected finite deflections with h1_m + h2_m > 0, "
                         f"but got {scene.h1_m!r}, {scene.h2_m!r}")


def _check_trajectory(scene: SynthScene, need_trajectory: bool) -> None:
    """path='arrays': all four trajectory arrays, of one length >= 2, finite, time increasing."""
    arrays = (scene.path_time_s, scene.path_x_m, scene.path_y_m, scene.path_heading_rad)
    if scene.path != "arrays" or not (need_trajectory or any(a is not None for a in arrays)):
        return
    if any(a is None for a in arrays):
        raise OptionError("synth path 'arrays' needs a trajectory: give {trajectory}=SIM.csv "
                          "(columns time_s,x_m,y_m,heading_rad) or path_time_s/path_x_m/path_y_m/"
                          "path_heading_rad", "trajectory")
    n = len(scene.path_time_s)
    if n < 2 or any(len(a) != n for a in arrays):
        raise UsageError(f"synth trajectory: expected >= 2 samples and equal lengths, but got lengths "
                         f"{[len(a) for a in arrays]}")
    t = np.asarray(scene.path_time_s, float)
    if not np.all(np.isfinite(np.r_[t, scene.path_x_m, scene.path_y_m, scene.path_heading_rad])):
        raise UsageError("synth trajectory: expected finite numbers, but got NaN or inf")
    if np.any(np.diff(t) <= 0):
        raise UsageError("synth trajectory: expected strictly increasing time_s")


def validate_scene(scene: SynthScene, *, need_trajectory: bool = True) -> SynthScene:
    """Check a scene's options; raise `UsageError` naming the option and the value.

    ``need_trajectory=False`` accepts ``path='arrays'`` without arrays yet (they come
    from a trajectory file or the model, see `pipeline.synth_scene`).
    """
    _check_value_types(scene)
    _check_signs_and_sizes(scene)
    _check_ranges(scene)
    _check_choices(scene)
    _check_colours(scene)
    _check_turn_and_deflections(scene)
    _check_trajectory(scene, need_trajectory)
    return scene


def scene_from_trajectory(time_s, x_m, y_m, heading_rad, *, base: SynthScene | None = None,
                          **overrides) -> SynthScene:
    """A scene whose reference point (the ``mid`` keypoint by default) follows a trajectory.

    This is the 'from-model' hook: render a `fishtrack.model.simulate` result.

    Parameters
    ----------
    time_s, x_m, y_m, heading_rad : array_like of shape (N,)
        The trajectory in the world frame (x right, y up, heading counter-clockwise from
        +x), e.g. the SIM columns. It is placed in the frame by translation (and scaled
        to fit when ``px_per_m`` is None); the translation is in ``geometry(scene)``.
        Frames after the last sample hold the last pose.
    base : SynthScene, optional
        Starting options (default ``PRESETS['from-model']``).
    **overrides
        Any other `SynthScene` field, e.g. ``h1_m``, ``h2_m``, ``bias``, ``n_frames``.
    """
    base = PRESETS["from-model"] if base is None else base
    t = np.asarray(time_s, float)
    scene = dataclasses.replace(
        base, path="arrays",
        path_time_s=tuple(t.tolist()), path_x_m=tuple(np.asarray(x_m, float).tolist()),
        path_y_m=tuple(np.asarray(y_m, float).tolist()),
        path_heading_rad=tuple(np.asarray(heading_rad, float).tolist()), **overrides)
    return validate_scene(scene)


# == geometry ===============================================================================
@dataclass(frozen=True)
class Geometry:
    """Derived, fixed quantities of a scene (scale, placement, wave)."""

    px_per_m: float
    offset_m: tuple  # added to the path's world coordinates to place it in the frame
    tail_amplitude_m: float  # A(L)
    tail_offset_m: float  # b(L), positive to the fish's left
    amp_scale: float  # multiplies c0, c1, c2
    ref_s_m: float  # reference point's axis coordinate
    widest_s_m: float


def _amp_scale(scene: SynthScene) -> float:
    nominal = scene.amp_c0 + scene.amp_c1 + scene.amp_c2  # A(L) / L
    if scene.h1_m is not None:
        target = 0.5 * (scene.h1_m + scene.h2_m)
    elif scene.tail_amplitude_m is not None:
        target = scene.tail_amplitude_m
    else:
        return 1.0
    if nominal <= 0:
        raise UsageError(f"synth amplitude envelope: expected amp_c0 + amp_c1 + amp_c2 > 0 to scale it, "
                         f"but got {nominal!r}")
    return target / (nominal * scene.body_length_m)


def _tail_offset(scene: SynthScene, tail_amp: float) -> float:
    if scene.h1_m is not None:
        return 0.5 * (scene.h2_m - scene.h1_m)
    return scene.bias * scene.bias_offset_per_unit * tail_amp


def motion_time(scene: SynthScene, time_s):
    """Time since the fish started to move (0 while it is still)."""
    return np.maximum(np.asarray(time_s, float) - scene.still_s, 0.0)


def arc_length_travelled(scene: SynthScene, time_s):
    """Arc length (m) of the reference point along the path: U * tau * ln cosh(t / tau)."""
    t = motion_time(scene, time_s)
    if scene.ramp_s <= 0:
        return scene.speed_m_per_s * t
    tau = scene.ramp_s
    x = t / tau
    # ln cosh x, stable for large x
    return scene.speed_m_per_s * tau * (np.abs(x) + np.log1p(np.exp(-2 * np.abs(x))) - math.log(2))


def _path_local(scene: SynthScene, sigma):
    """Path point and heading at arc length sigma (m), before placement (start at 0, 0)."""
    sigma = np.asarray(sigma, float)
    h0 = math.radians(scene.heading0_deg)
    if scene.path == "straight":
        return sigma * math.cos(h0), sigma * math.sin(h0), np.full_like(sigma, h0)
    if scene.path == "arc":
        r = scene.turn_radius_m
        h = h0 + sigma / r
        return r * (np.sin(h) - math.sin(h0)), -r * (np.cos(h) - math.cos(h0)), h
    if scene.path == "s-curve":
        grid, cx, cy = _s_curve_table(scene)
        if sigma.size and (sigma.min() < grid[0] or sigma.max() > grid[-1]):
            grid, cx, cy = _s_curve_table(scene, float(min(sigma.min(), grid[0])), float(max(sigma.max(), grid[-1])))
        amp = math.radians(scene.s_amplitude_deg)
        return (np.interp(sigma, grid, cx), np.interp(sigma, grid, cy),
                h0 + amp * np.sin(2 * np.pi * sigma / scene.s_wavelength_m))
    raise AssertionError(scene.path)


@functools.lru_cache(maxsize=8)
def _s_curve_table(scene: SynthScene, lo: float | None = None, hi: float | None = None):
    """The s-curve's position on a fine arc-length grid (trapezoid quadrature, 0.2 mm).

    Heading ``h0 + amp sin(2 pi sigma / wavelength)``; position 0 at sigma = 0. The
    default range covers the body behind the start and the whole clip.
    """
    if lo is None:
        lo = -1.5 * scene.body_length_m - 0.1
    if hi is None:
        hi = float(arc_length_travelled(scene, (scene.n_frames - 1) / scene.fps)) + scene.body_length_m + 0.1
    h0 = math.radians(scene.heading0_deg)
    amp = math.radians(scene.s_amplitude_deg)
    grid = np.unique(np.concatenate([np.linspace(lo, hi, int(np.ceil((hi - lo) / 2e-4)) + 2), [0.0]]))
    hg = h0 + amp * np.sin(2 * np.pi * grid / scene.s_wavelength_m)
    cx = np.concatenate([[0], np.cumsum(0.5 * (np.cos(hg[1:]) + np.cos(hg[:-1])) * np.diff(grid))])
    cy = np.concatenate([[0], np.cumsum(0.5 * (np.sin(hg[1:]) + np.sin(hg[:-1])) * np.diff(grid))])
    i0 = int(np.searchsorted(grid, 0.0))
    return grid, cx - cx[i0], cy - cy[i0]


@functools.lru_cache(maxsize=8)
def _arrays(scene: SynthScene):
    return (np.asarray(scene.path_time_s, float), np.asarray(scene.path_x_m, float),
            np.asarray(scene.path_y_m, float), np.unwrap(np.asarray(scene.path_heading_rad, float)))


def _arrays_pose(scene: SynthScene, time_s):
    """Reference-point pose from the explicit trajectory (linear interpolation, held at its ends)."""
    t, x, y, h = _arrays(scene)
    tt = np.asarray(time_s, float)
    return np.interp(tt, t, x), np.interp(tt, t, y), np.interp(tt, t, h)


def _half_width_profile(scene: SynthScene, u):
    """Half-width (m) of body + fin at axis fraction u = s / L (0 snout, 1 tail tip)."""
    u = np.asarray(u, float)
    a, p = scene.widest_at, scene.peduncle_at
    half = 0.5 * scene.body_width_m
    pw = scene.peduncle_width_frac
    out = np.zeros_like(u)
    head = u <= a
    # blunt rounded head: an ellipse quadrant, widest at u = a
    out[head] = np.sqrt(np.clip(1 - ((a - u[head]) / a) ** 2, 0, 1))
    mid = (u > a) & (u <= p)
    v = (u[mid] - a) / (p - a)
    out[mid] = pw + (1 - pw) * np.cos(0.5 * np.pi * v) ** scene.taper_power
    tail = u > p
    if scene.fin == "none":
        out[tail] = pw * np.clip(1 - (u[tail] - p) / (1 - p), 0, 1) ** 0.5 + 0.0
    else:
        v = (u[tail] - p) / (1 - p)
        span = 0.5 * scene.fin_span_frac
        out[tail] = pw + (span - pw) * v
    return half * out


def _tail_excursions(scene, geo, n: int = 180):
    """(H1, H2): the tail tip's peak excursions right / left of the path over one cycle."""
    L = scene.body_length_m
    times = scene.still_s + np.arange(n) / (n * scene.tail_beat_hz)
    lat = np.array([_midline_world(scene, geo, float(t), s_m=np.array([L]))[2][0] for t in times])
    return -float(lat.min()), float(lat.max())


def _ref_pose(scene, geo, time_s: float):
    """World pose (x_m, y_m, heading_rad) of the reference point on its path at a time."""
    if scene.path == "arrays":
        x, y, h = (float(v[0]) for v in _arrays_pose(scene, [time_s]))
    else:
        x, y, h = (float(v[0]) for v in _path_local(scene, arc_length_travelled(scene, [time_s])))
    return x + geo.offset_m[0], y + geo.offset_m[1], h


def _axis_distances(scene, geo, times, centres, n_per_cycle):
    """Tail distance from the neutral axis line at `times`, the line from the cycle centred
    on each of `centres` (mean head and mid in the frame moving with the reference)."""
    L = scene.body_length_m
    s_key = np.array([0.0, geo.widest_s_m, L])
    period = 1.0 / scene.tail_beat_hz

    def local(t):
        x, y, _ = _midline_world(scene, geo, float(t), s_m=s_key)
        xr, yr, hr = _ref_pose(scene, geo, float(t))
        c, sn = math.cos(hr), math.sin(hr)
        return np.column_stack([c * (x - xr) + sn * (y - yr), -sn * (x - xr) + c * (y - yr)])

    out = np.empty(len(times))
    axes = {}
    for i, (t, tc) in enumerate(zip(times, centres)):
        if tc not in axes:
            cyc = np.array([local(tc + (j / n_per_cycle - 0.5) * period) for j in range(n_per_cycle)])
            head, mid = cyc[:, 0].mean(axis=0), cyc[:, 1].mean(axis=0)
            axes[tc] = (head - mid) / np.linalg.norm(head - mid), mid
        (ux, uy), mid = axes[tc]
        tail = local(t)[2] - mid
        out[i] = ux * tail[1] - uy * tail[0]
    return out


def axis_deflections(scene, geo, n_per_cycle: int = 180):
    """The tail tip's signed distance (m, positive left) from the body's neutral axis line.

    The H1 / H2 definition (Table 5.1) shared with `fishtrack.kinematics.analysis`: the neutral
    axis is the straight line through the beat-free mid keypoint along the beat-free
    direction mid -> snout (the front body's axis, from which the thesis's tail
    deflection H and tail angle ``tan psi = H / (L - a)``, Eq. 2.9 / 2.15, are measured).
    "Beat-free" = the mean over one beat cycle in the frame moving with the reference
    point (translated to it, turned by its path heading), in which a steady swimmer's
    shape is periodic. For a straight path or an explicit trajectory (the body laid
    straight along the heading) the mean tail offset is the bias offset ``b(L)``; for
    a body that follows a curved path (``body_follows_path`` on an arc or s-curve) the
    body's bend along the path adds to it, as it does for a real fish (its tail does sit
    to the inside of the turn).

    Returns
    -------
    (H1, H2, mean_offset) : floats, m
        Steady scenes: minus the minimum and the maximum over one beat cycle (180 samples)
        and the cycle mean. The s-curve, whose bend keeps changing: the means over the
        clip's beat cycles of the distance at the beat's extreme instants (the wave's
        ``sin = -1 / +1`` at the tail, as `fishtrack.kinematics.analysis` values each peak), and
        the mean of the two.
    """
    f = scene.tail_beat_hz
    if scene.path != "s-curve":
        times = scene.still_s + np.arange(n_per_cycle) / (n_per_cycle * f)
        centre = np.full(n_per_cycle, scene.still_s + 0.5 / f)
        d = _axis_distances(scene, geo, times, centre, n_per_cycle)
        return -float(d.min()), float(d.max()), float(d.mean())
    k_l = 2 * np.pi / scene.wavelength_bl  # k L
    duration = (scene.n_frames - 1) / scene.fps
    n = np.arange(-int(duration * f) - 3, 3)  # sin(k L - 2 pi f t): later peaks have lower n
    peaks = {}
    for key, phase in (("max", 0.5 * np.pi), ("min", -0.5 * np.pi)):
        tm = scene.still_s + (k_l - phase - 2 * np.pi * n) / (2 * np.pi * f)
        tm = np.sort(tm[(tm >= scene.still_s + 0.5 / f) & (tm <= duration - 0.5 / f)])
        peaks[key] = _axis_distances(scene, geo, tm, tm, 60)
    h1, h2 = -float(peaks["min"].mean()), float(peaks["max"].mean())
    return h1, h2, 0.5 * (h2 - h1)


@functools.lru_cache(maxsize=32)
def geometry(scene: SynthScene) -> Geometry:
    """Scale, placement and wave constants of the scene (see `SynthScene.px_per_m`).

    The envelope's scale and the bias offset are adjusted (a few fixed-point steps)
    until the *measured* excursions of the inextensible midline's tail tip equal the
    requested ones (``h1_m``/``h2_m``, or the amplitude A(L) from ``tail_amplitude_m`` or
    the envelope, and the bias offset), to ~1e-5 relative: bending shortens the
    axial reach of the tail, which would otherwise lower its amplitude by a few %.
    """
    validate_scene(scene)
    L = scene.body_length_m
    amp_scale = _amp_scale(scene)
    tail_amp = amp_scale * (scene.amp_c0 + scene.amp_c1 + scene.amp_c2) * L
    tail_off = _tail_offset(scene, tail_amp)
    ref_s = (scene.widest_at if scene.ref_at is None else scene.ref_at) * L
    g0 = Geometry(px_per_m=1.0, offset_m=(0.0, 0.0), tail_amplitude_m=tail_amp, tail_offset_m=tail_off,
                  amp_scale=amp_scale, ref_s_m=ref_s, widest_s_m=scene.widest_at * L)
    if tail_amp > 0:
        target_amp, target_off = tail_amp, tail_off
        for _ in range(5):
            h1, h2 = _tail_excursions(scene, g0)
            amp_m, off_m = 0.5 * (h1 + h2), 0.5 * (h2 - h1)
            if amp_m <= 0:
                break
            g0 = dataclasses.replace(g0, amp_scale=g0.amp_scale * target_amp / amp_m,
                                     tail_offset_m=g0.tail_offset_m + target_off - off_m)
            if abs(amp_m - target_amp) < 1e-5 * target_amp and abs(off_m - target_off) < 1e-5 * L:
                break
    if scene.px_per_m is not None and scene.start_x_px is not None and scene.start_y_px is not None:
        ppm = scene.px_per_m
        x_ref, y_ref = _ref_world(scene, g0, np.array([0.0]))
        x0 = scene.start_x_px * scene.pixel_aspect / ppm - x_ref[0]
        y0 = -scene.start_y_px / ppm - y_ref[0]
        return dataclasses.replace(g0, px_per_m=ppm, offset_m=(float(x0), float(y0)))
    # extent of every body point over the clip, in unplaced world metres
    times = np.linspace(0, (scene.n_frames - 1) / scene.fps, min(scene.n_frames, 60))
    xs, ys = [], []
    for t in times:
        mx, my, _ = _midline_world(scene, g0, float(t), n=24)
        xs.append(mx)
        ys.append(my)
    xs, ys = np.concatenate(xs), np.concatenate(ys)
    pad = 0.6 * scene.body_width_m + tail_amp
    x_lo, x_hi = xs.min() - pad, xs.max() + pad
    y_lo, y_hi = ys.min() - pad, ys.max() + pad
    if scene.px_per_m is None:
        avail_x = scene.width_px * scene.pixel_aspect - 2 * scene.margin_px
        avail_y = scene.height_px - 2 * scene.margin_px
        if avail_x <= 0 or avail_y <= 0:
            raise UsageError(f"synth option 'margin_px': expected less than half the frame, "
                             f"but got {scene.margin_px!r}")
        ppm = min(avail_x / (x_hi - x_lo), avail_y / (y_hi - y_lo))
    else:
        ppm = scene.px_per_m
    # centre of the frame, in world metres (pixel centres run 0 .. W-1)
    cx = 0.5 * (scene.width_px - 1) * scene.pixel_aspect / ppm
    cy = -0.5 * (scene.height_px - 1) / ppm
    x0 = cx - 0.5 * (x_lo + x_hi)
    y0 = cy - 0.5 * (y_lo + y_hi)
    if scene.start_x_px is not None or scene.start_y_px is not None:
        x_ref, y_ref = _ref_world(scene, g0, np.array([0.0]))
        if scene.start_x_px is not None:
            x0 = scene.start_x_px * scene.pixel_aspect / ppm - x_ref[0]
        if scene.start_y_px is not None:
            y0 = -scene.start_y_px / ppm - y_ref[0]
    return dataclasses.replace(g0, px_per_m=float(ppm), offset_m=(float(x0), float(y0)))


def _ref_world(scene, geo, time_s):
    if scene.path == "arrays":
        x, y, _ = _arrays_pose(scene, time_s)
    else:
        x, y, _ = _path_local(scene, arc_length_travelled(scene, time_s))
    return x + geo.offset_m[0], y + geo.offset_m[1]


def lateral_m(scene: SynthScene, geo: Geometry, x_m, time_s: float):
    """Lateral displacement h(x, t) (m, positive to the fish's left) at axial coordinate x."""
    L = scene.body_length_m
    x_m = np.asarray(x_m, float)
    u = x_m / L
    amp = geo.amp_scale * L * (scene.amp_c0 + scene.amp_c1 * u + scene.amp_c2 * u ** 2)
    k = 2 * np.pi / (scene.wavelength_bl * L)
    t = float(motion_time(scene, time_s))  # 0 while still: the pose of the first moving instant
    return amp * np.sin(k * x_m - 2 * np.pi * scene.tail_beat_hz * t) + geo.tail_offset_m * _bias_shape(scene, geo, x_m)


def _bias_shape(scene, geo, x_m):
    """Shape of the bias bend, 0 from the snout to the mid keypoint, 1 at the tail tip.

    ``((s - s_mid) / (L - s_mid))^2`` behind the mid (the widest cross-section), 0 ahead
    of it: like the thesis's robot (a rigid front, the actuator's moment applied at a,
    Eq. 2.9), the bias bends only the body behind the mid, so the beat-free line
    mid -> snout stays on the neutral line and the tail's mean offset from it is the
    bias offset ``b(L)`` (the H1 / H2 definition of `truth_summary`).
    ``bias_bend='whole-body'``: ``(s / L)^2``, the whole body bent (the renderer before
    2026-12; the committed arc and colour_robot samples use it), whose bent front tilts
    the mid -> snout line, so that H1 / H2 differ from the requested ones.
    """
    L = scene.body_length_m
    if scene.bias_bend == "whole-body":
        return (np.asarray(x_m, float) / L) ** 2
    s0 = geo.widest_s_m
    return np.clip((np.asarray(x_m, float) - s0) / (L - s0), 0.0, None) ** 2


def _axial_world(scene, geo, time_s: float, x_m):
    """World points (placed) of the midline at axial coordinates x_m, and h there."""
    h = lateral_m(scene, geo, x_m, time_s)
    if scene.path == "arrays" or not scene.body_follows_path:
        if scene.path == "arrays":
            xr, yr, hr = (float(v[0]) for v in _arrays_pose(scene, [time_s]))
        else:
            xr, yr, hr = (float(v[0]) for v in _path_local(scene, arc_length_travelled(scene, [time_s])))
        along = geo.ref_s_m - x_m  # forward of the reference point is positive
        x = xr + along * math.cos(hr) - h * math.sin(hr)
        y = yr + along * math.sin(hr) + h * math.cos(hr)
    else:
        sigma = float(arc_length_travelled(scene, time_s)) + geo.ref_s_m - x_m
        px, py, ph = _path_local(scene, sigma)
        x = px - h * np.sin(ph)
        y = py + h * np.cos(ph)
    return x + geo.offset_m[0], y + geo.offset_m[1], h


def _midline_world(scene, geo, time_s: float, *, s_m=None, n: int = 120):
    """Midline points (world metres, placed) at arc lengths s_m from the snout.

    The midline is inextensible: the point at arc length s is found on the bent curve
    (fine polyline, 0.2 % of L per segment), so the snout-to-tail arc is always
    ``body_length_m`` however the body bends.

    Returns
    -------
    x_m, y_m : ndarray of shape (len(s_m),)
    h_m : ndarray, the lateral displacement from the swimming path at those points
    """
    L = scene.body_length_m
    if s_m is None:
        s_m = np.linspace(0, L, n)
    s_m = np.asarray(s_m, float)
    grid = np.linspace(0, 1.25 * L, 626)
    gx, gy, _ = _axial_world(scene, geo, time_s, grid)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(gx), np.diff(gy)))])
    x_axial = np.interp(s_m, arc, grid)
    x, y, h = _axial_world(scene, geo, time_s, x_axial)
    return x, y, h


def camera_offset_px(scene: SynthScene, time_s: float) -> tuple[float, float]:
    """Image displacement (dx, dy) px of the whole view at a time (the camera shift)."""
    at = scene.camera_shift_at_s if scene.camera_shift_at_s is not None else 0.5 * (scene.n_frames - 1) / scene.fps
    if scene.camera_shift_px == 0 or time_s < at:
        return 0.0, 0.0
    a = math.radians(scene.camera_shift_angle_deg)
    return scene.camera_shift_px * math.cos(a), scene.camera_shift_px * math.sin(a)


def _to_px(scene, geo, x_m, y_m, time_s: float | None = None):
    dx, dy = (0.0, 0.0) if time_s is None else camera_offset_px(scene, time_s)
    return np.asarray(x_m) * geo.px_per_m / scene.pixel_aspect + dx, -np.asarray(y_m) * geo.px_per_m + dy


def _outline_px(scene: SynthScene, geo: Geometry, time_s: float, n: int = 160):
    """Body and fin outline polygons in pixel coordinates, and the midline samples."""
    L = scene.body_length_m
    u_nodes = np.unique(np.concatenate([
        np.linspace(0, scene.widest_at, n // 3) ** 1.0,
        np.linspace(scene.widest_at, 1.0, n - n // 3),
        [scene.peduncle_at, scene.widest_at],
    ]))
    # denser near the rounded snout, where the ellipse turns fast
    u_nodes = np.unique(np.concatenate([u_nodes, scene.widest_at * (1 - np.cos(np.linspace(0, np.pi / 2, 24)))]))
    keep = np.concatenate([[True], np.diff(u_nodes) > 1e-6])
    keep |= np.isin(u_nodes, [scene.widest_at, scene.peduncle_at])  # exact nodes where truth is taken
    u_nodes = u_nodes[keep]
    u_nodes = u_nodes[np.concatenate([np.diff(u_nodes) > 1e-9, [True]])]
    s = u_nodes * L
    x, y, _ = _midline_world(scene, geo, time_s, s_m=s)
    X, Y = _to_px(scene, geo, x, y, time_s)
    # normals of the midline in the *square* (metre-proportional) frame, to stay perpendicular
    xs = X * scene.pixel_aspect
    tx, ty = np.gradient(xs, s), np.gradient(Y, s)
    norm = np.hypot(tx, ty)
    tx, ty = tx / norm, ty / norm
    # left of the fish (world y up) is, in image coordinates (y down), the normal (ty, -tx)
    nx, ny = ty, -tx
    w = _half_width_profile(scene, u_nodes) * geo.px_per_m
    left = np.c_[xs + w * nx, Y + w * ny]
    right = np.c_[xs - w * nx, Y - w * ny]
    ped = np.searchsorted(u_nodes, scene.peduncle_at)

    def outline(start, stop):
        """Polygon of the ribbon between nodes start..stop, with the fork lobes at the end."""
        pl, pr = left[start: stop + 1], right[start: stop + 1]
        if stop == len(u_nodes) - 1 and scene.fin == "forked" and scene.fork_depth_bl > 0:
            tip = np.array([xs[-1], Y[-1]])
            t_end = np.array([tx[-1], ty[-1]])  # points from snout to tail
            n_end = np.array([nx[-1], ny[-1]])
            depth = scene.fork_depth_bl * L * geo.px_per_m
            span = 0.5 * scene.fin_span_frac * scene.body_width_m * geo.px_per_m
            lobes = [tip + depth * t_end + span * n_end, tip, tip + depth * t_end - span * n_end]
            poly = np.vstack([pl, *lobes, pr[::-1]])
        else:
            poly = np.vstack([pl, pr[::-1]])
        poly[:, 0] /= scene.pixel_aspect
        return poly

    last = len(u_nodes) - 1
    if scene.fin == "none" or scene.fin_alpha >= 1:
        return outline(0, last), None  # one opaque outline: no seam between body and fin
    # a see-through fin starts a little inside the body, which is drawn over it: no seam
    return outline(0, ped), outline(int(np.searchsorted(u_nodes, scene.peduncle_at - 0.03)), last)


# == anti-aliased coverage ====================================================================
def polygon_coverage(poly_px, *, x0: int, y0: int, width: int, height: int, supersample: int = 8):
    """Fraction of each pixel covered by a polygon (even-odd rule).

    Exact horizontal coverage on ``supersample`` sub-rows per pixel row.

    Parameters
    ----------
    poly_px : ndarray of shape (V, 2)
        Vertices (x, y) in pixel coordinates ((0, 0) = centre of the top-left pixel).
    x0, y0, width, height : int
        The window of pixels to compute: columns ``x0 .. x0 + width - 1``, rows
        ``y0 .. y0 + height - 1``.

    Returns
    -------
    ndarray of shape (height, width), float64 in [0, 1]
    """
    poly = np.asarray(poly_px, float)
    ax, ay = poly[:, 0], poly[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    ss = int(supersample)
    rows = y0 - 0.5 + (np.arange(height * ss) + 0.5) / ss  # sub-row centres
    Yr = rows[:, None]
    lo, hi = np.minimum(ay, by), np.maximum(ay, by)
    cross = (Yr >= lo) & (Yr < hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = ax + (Yr - ay) * (bx - ax) / (by - ay)
    xi = np.where(cross, xi, np.inf)
    xi.sort(axis=1)
    n_cross = cross.sum(axis=1)
    max_c = int(n_cross.max()) if n_cross.size else 0
    cov = np.zeros((height * ss, width + 2))
    if max_c >= 2:
        xi = xi[:, :max_c - max_c % 2]
        starts, ends = xi[:, 0::2], xi[:, 1::2]
        valid = np.isfinite(ends)
        r_idx = np.broadcast_to(np.arange(height * ss)[:, None], starts.shape)[valid]
        for edge, sign in ((starts[valid], 1.0), (ends[valid], -1.0)):
            e = np.clip(edge - x0 + 0.5, 0, width)  # in units where pixel j spans [j, j+1)
            p = np.floor(e).astype(int)
            f = e - p
            np.add.at(cov, (r_idx, p), sign * (1 - f))
            np.add.at(cov, (r_idx, p + 1), sign * f)
    cov = np.cumsum(cov, axis=1)[:, :width]
    return np.clip(cov.reshape(height, ss, width).mean(axis=1), 0.0, 1.0)


def polygon_coverage_2d(poly_px, *, x0: int, y0: int, width: int, height: int, supersample: int = 8):
    """Like `polygon_coverage`, but exact for edges of any direction (to ~1e-3).

    Sub-row sampling is exact where the outline is steeper than 45 degrees (the covered
    length is linear in y within a pixel) and quantised where it is shallow; a second pass
    with x and y swapped has the opposite property. The two are blended per pixel by the
    local edge direction (the coverage gradient), so a horizontal edge at y = 54.6 gives
    exactly 0.9 of its pixel instead of a multiple of 1 / supersample.
    """
    import cv2

    poly = np.asarray(poly_px, float)
    rows = polygon_coverage(poly, x0=x0, y0=y0, width=width, height=height, supersample=supersample)
    cols = polygon_coverage(poly[:, ::-1], x0=y0, y0=x0, width=height, height=width, supersample=supersample).T
    gx = cv2.Sobel(rows, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(rows, cv2.CV_64F, 0, 1, ksize=3)
    g2 = gx * gx + gy * gy
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(g2 > 0, gy * gy / g2, 0.5)  # 1 where the edge runs along x
    return (1 - w) * rows + w * cols


def _fish_patch(scene: SynthScene, geo: Geometry, time_s: float):
    """Coverage of body and fin in the window of pixels around the fish.

    Returns ``None`` when the fish is wholly outside the frame, else
    ``(rows, cols, body, fin)`` with slices into the frame and two (h, w) arrays.
    """
    H, W = scene.height_px, scene.width_px
    body, fin = _outline_px(scene, geo, time_s)
    pts = body if fin is None else np.vstack([body, fin])
    x_lo = max(int(np.floor(pts[:, 0].min() + 0.5)) - 1, 0)
    x_hi = min(int(np.floor(pts[:, 0].max() + 0.5)) + 2, W)
    y_lo = max(int(np.floor(pts[:, 1].min() + 0.5)) - 1, 0)
    y_hi = min(int(np.floor(pts[:, 1].max() + 0.5)) + 2, H)
    if x_hi <= x_lo or y_hi <= y_lo:
        return None
    win = dict(x0=x_lo, y0=y_lo, width=x_hi - x_lo, height=y_hi - y_lo, supersample=scene.supersample)
    body_c = polygon_coverage_2d(body, **win)
    fin_c = polygon_coverage_2d(fin, **win) if fin is not None else np.zeros_like(body_c)
    return np.s_[y_lo:y_hi], np.s_[x_lo:x_hi], body_c, fin_c


def fish_coverage(scene: SynthScene, geo: Geometry | None = None, time_s: float = 0.0):
    """Coverage of body and fin over the whole frame at a time.

    Returns
    -------
    body, fin : ndarray of shape (H, W), float in [0, 1]
        ``fin`` is zero unless the fin is see-through (``fin_alpha < 1``): an opaque fin
        is part of the body outline.
    """
    geo = geometry(scene) if geo is None else geo
    body_c = np.zeros((scene.height_px, scene.width_px))
    fin_c = np.zeros_like(body_c)
    patch = _fish_patch(scene, geo, time_s)
    if patch is not None:
        rows, cols, b, f = patch
        body_c[rows, cols] = b
        fin_c[rows, cols] = f
    return body_c, fin_c


# == rendering ==============================================================================
def colours(scene: SynthScene):
    """(background, fish, fin) RGB as float arrays of shape (3,)."""
    bg, fish = _DEFAULT_COLOURS[scene.polarity]
    bg = np.array(scene.background_rgb if scene.background_rgb is not None else bg, float)
    fish = np.array(scene.fish_rgb if scene.fish_rgb is not None else fish, float)
    fin = np.array(scene.fin_rgb, float) if scene.fin_rgb is not None else fish
    return bg, fish, fin


@dataclass(frozen=True)
class _StaticScene:
    """What every frame of a render shares: the fish-free layers, the pixel grids, the
    caustic waves and the fish's colours."""

    layers: tuple  # (static image, illumination, scene background) with the camera still
    shifted: tuple  # the same layers after the camera's shift (or `layers` when it never shifts)
    xx: np.ndarray  # (H, W) pixel x, float32
    yy: np.ndarray  # (H, W) pixel y, float32
    caustic_waves: tuple  # (directions rad, phases rad, speeds Hz) of the three caustic waves
    fish_rgb: np.ndarray
    fin_rgb: np.ndarray


def _illumination_gain(scene: SynthScene, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """The (H, W) illumination factor: a linear gradient across the frame, 1 at its centre."""
    H, W = scene.height_px, scene.width_px
    theta = math.radians(scene.gradient_angle_deg)
    ramp = ((xx - 0.5 * (W - 1)) * math.cos(theta) + (yy - 0.5 * (H - 1)) * math.sin(theta))
    ramp /= max(float(np.abs(ramp).max()), 1.0)
    return (1.0 + 0.5 * scene.gradient * ramp).astype(np.float32)


def _reflection_levels(scene: SynthScene, rng: np.random.Generator, xx: np.ndarray, yy: np.ndarray) -> np.ndarray:
    """The (H, W) light (levels) of the Gaussian spots of surface reflections, at random places."""
    H, W = scene.height_px, scene.width_px
    refl = np.zeros((H, W), np.float32)
    for _ in range(scene.n_reflections):
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        r = scene.reflection_radius_px * rng.uniform(0.6, 1.4)
        refl += np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * r * r)).astype(np.float32)
    refl *= scene.reflection_strength
    return refl


def _clutter_coverage(scene: SynthScene, rng: np.random.Generator) -> np.ndarray:
    """The (H, W, 1) coverage of fish-coloured debris (random ellipses) and tank walls."""
    H, W = scene.height_px, scene.width_px
    clutter = np.zeros((H, W))
    for _ in range(scene.n_debris):
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        a, b = scene.debris_radius_px * rng.uniform(0.5, 1.5, 2)
        rot = rng.uniform(0, np.pi)
        th = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        ex, ey = a * np.cos(th), b * np.sin(th)
        poly = np.c_[cx + ex * math.cos(rot) - ey * math.sin(rot), cy + ex * math.sin(rot) + ey * math.cos(rot)]
        clutter = np.maximum(clutter, polygon_coverage(poly, x0=0, y0=0, width=W, height=H, supersample=4))
    if scene.wall_px > 0:
        w = scene.wall_px
        for poly in (np.array([[-1, -1], [w - 0.5, -1], [w - 0.5, H], [-1, H]]),
                     np.array([[-1, H - 0.5 - w], [W, H - 0.5 - w], [W, H], [-1, H]])):
            clutter = np.maximum(clutter, polygon_coverage(poly, x0=0, y0=0, width=W, height=H, supersample=4))
    return clutter.astype(np.float32)[..., None]


def _static_scene(scene: SynthScene, rng: np.random.Generator) -> _StaticScene:
    """The parts of the scene that do not change with time, drawn from `rng` in a fixed order
    (so they do not depend on which frames are rendered)."""
    import cv2

    H, W = scene.height_px, scene.width_px
    bg, fish, fin = (c.astype(np.float32) for c in colours(scene))
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    illum = _illumination_gain(scene, xx, yy)
    refl = _reflection_levels(scene, rng, xx, yy)
    clutter = _clutter_coverage(scene, rng)
    # the static scene without the fish, and the factor that turns fish coverage into light
    scene_bg = bg * (1 - clutter) + fish * clutter
    static = scene_bg * illum[..., None] + refl[..., None]
    layers = (static, illum, scene_bg)
    shifted = layers
    if scene.camera_shift_px > 0:
        dx, dy = camera_offset_px(scene, float("inf"))
        M = np.float32([[1, 0, dx], [0, 1, dy]])
        shifted = tuple(cv2.warpAffine(np.ascontiguousarray(im), M, (W, H), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE) for im in layers)
    caustic_waves = (rng.uniform(0, 2 * np.pi, 3), rng.uniform(0, 2 * np.pi, 3), rng.uniform(0.5, 1.5, 3))
    return _StaticScene(layers=layers, shifted=shifted, xx=xx, yy=yy, caustic_waves=caustic_waves,
                        fish_rgb=fish, fin_rgb=fin)


def _caustic_pattern(scene: SynthScene, still: _StaticScene, time_s: float) -> np.ndarray:
    """The (H, W) caustics at `time_s`: three travelling cosine waves, squared into bright ridges in [0, 1]."""
    H, W = scene.height_px, scene.width_px
    kk = 2 * np.pi / scene.caustics_scale_px
    xx, yy = still.xx, still.yy
    pat = np.zeros((H, W), np.float32)
    for d, ph, sp in zip(*still.caustic_waves):
        pat += np.cos(kk * (xx * math.cos(d) + yy * math.sin(d)) - 2 * np.pi * sp * time_s + ph)
    return (pat / 3.0) ** 2


def _glare_levels(scene: SynthScene, still: _StaticScene, time_s: float) -> np.ndarray:
    """The (H, W) light (levels) of the glare band along the top edge at `time_s`: full
    within ``glare_px`` of the edge, fading over a third of that beyond, dimming and
    brightening by ``glare_shimmer`` (deterministic: no draw from the scene's random stream,
    so adding it changes no other option's frames)."""
    depth = scene.glare_px
    profile = np.clip(1.0 - (still.yy - depth) / (0.35 * depth), 0.0, 1.0)
    # the band dims a little (sunlight on the wall) and, with `glare_s`, fades out over
    # 0.2 s from then on: a large region that no background of the whole clip has
    wave = math.cos(2 * np.pi * 0.3 * time_s)
    on = 1.0 if scene.glare_s <= 0 else min(1.0, max(0.0, (scene.glare_s - time_s) / 0.2 + 1.0))
    profile = profile * on
    return (scene.glare_strength * profile * (1.0 + scene.glare_shimmer * wave)).astype(np.float32)


def probe_segment_px(scene: SynthScene, time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The probe's base and tip, (x, y) px each, at `time_s`: it reaches ``probe_px`` up
    from three quarters of the width, 12 px above the bottom edge (the holder beyond it out of
    the light, as larva_touch_probe.mov's), swinging +-25 degrees
    about the vertical with a 3 s period and sliding in and out by a fifth of its length."""
    W, H = scene.width_px, scene.height_px
    base = np.array([0.75 * W, H - 12.0])
    angle = math.radians(25.0) * math.sin(2 * np.pi * time_s / 3.0)
    reach = scene.probe_px * (0.9 + 0.1 * math.sin(2 * np.pi * time_s / 1.7))
    return base, base + reach * np.array([math.sin(angle), -math.cos(angle)])


def _probe_coverage(scene: SynthScene, time_s: float) -> np.ndarray:
    """The (H, W) coverage of the probe (a thin rod, `probe_segment_px`)."""
    base, tip = probe_segment_px(scene, time_s)
    d = (tip - base) / max(float(np.hypot(*(tip - base))), 1e-9)
    n = np.array([-d[1], d[0]]) * 0.5 * scene.probe_width_px
    poly = np.array([base + n, tip + n, tip - n, base - n])
    return polygon_coverage(poly, x0=0, y0=0, width=scene.width_px, height=scene.height_px, supersample=4)


def _shadow_factor(scene: SynthScene, patch) -> np.ndarray | None:
    """The (H, W) factor of the floor's light under the fish's shadow (1: no shadow): the
    fish's coverage (`_fish_patch`, fin by its opacity) moved by ``shadow_px`` in direction
    ``shadow_angle_deg``, blurred by ``shadow_blur_px``, times ``shadow_strength``, taken off
    1. None when the fish is out of view."""
    import cv2

    if patch is None:
        return None
    rows, cols, b, f = patch
    cover = np.zeros((scene.height_px, scene.width_px), np.float32)
    cover[rows, cols] = np.maximum(b, f * scene.fin_alpha)
    a = math.radians(scene.shadow_angle_deg)
    move = np.float32([[1, 0, scene.shadow_px * math.cos(a)], [0, 1, scene.shadow_px * math.sin(a)]])
    cover = cv2.warpAffine(cover, move, (scene.width_px, scene.height_px), flags=cv2.INTER_LINEAR)
    if scene.shadow_blur_px > 0:
        cover = cv2.GaussianBlur(cover, (0, 0), scene.shadow_blur_px)
    return 1.0 - scene.shadow_strength * cover


def _exposure(scene: SynthScene, geo: Geometry, still: _StaticScene, time_s: float) -> np.ndarray:
    """The frame's light (H, W, 3 float32, levels) at one instant: the scene, caustics and the fish."""
    st, il, sb = still.layers if camera_offset_px(scene, time_s) == (0.0, 0.0) else still.shifted
    if scene.caustics > 0:
        pat = _caustic_pattern(scene, still, time_s)
        light = il * (1 + scene.caustics * (2 * pat - 0.5))
        img = sb * light[..., None] + (st - sb * il[..., None])  # (the last term: reflections)
    else:
        light = il
        img = st.copy()
    if scene.glare_px > 0:
        img += _glare_levels(scene, still, time_s)[..., None]
    if scene.probe_px > 0:
        cover = _probe_coverage(scene, time_s)[..., None]
        img += cover * scene.probe_contrast * (still.fish_rgb - sb) * light[..., None]
    patch = _fish_patch(scene, geo, time_s)
    shade = _shadow_factor(scene, patch) if scene.shadow_px > 0 and scene.shadow_strength > 0 else None
    if shade is not None:
        img *= shade[..., None]
    if patch is not None:
        rows, cols, b, f = patch
        b = b.astype(np.float32)[..., None]
        f = (f * scene.fin_alpha).astype(np.float32)[..., None]
        under = sb[rows, cols] if shade is None else sb[rows, cols] * shade[rows, cols][..., None]
        # fin over the background, body over both: linear in the coverages
        delta = f * (still.fin_rgb - under) * (1 - b) + b * (still.fish_rgb - under)
        img[rows, cols] += delta * light[rows, cols][..., None]
    return img


def _shutter(scene: SynthScene, geo: Geometry, still: _StaticScene, time_s: float) -> np.ndarray:
    """The frame's light averaged over the open shutter centred on `time_s` (motion blur)."""
    if scene.motion_blur_samples <= 1 or scene.exposure_frac <= 0:
        return _exposure(scene, geo, still, time_s)
    # the shutter is open exposure_frac of a frame interval, centred on t
    n = scene.motion_blur_samples
    offsets = ((np.arange(n) + 0.5) / n - 0.5) * scene.exposure_frac / scene.fps
    return sum(_exposure(scene, geo, still, time_s + dt) for dt in offsets) / n


def _camera_frame(scene: SynthScene, img: np.ndarray, gain: float, noise_seed, frame_idx: int) -> np.ndarray:
    """The uint8 frame the camera records from the light: flicker gain, blur, noise, time-stamp text."""
    import cv2

    if gain != 1.0:
        img *= gain
    if scene.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), scene.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if scene.noise_std > 0:
        img += np.random.default_rng(noise_seed).normal(0, scene.noise_std, img.shape).astype(np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if scene.text:
        label = f"{frame_idx / scene.fps:08.3f} s  #{frame_idx:05d}"
        H = scene.height_px
        cv2.putText(out, label, (4, H - 6), cv2.FONT_HERSHEY_SIMPLEX, max(0.3, H / 600), (255, 255, 255), 1,
                    cv2.LINE_AA)
    return out


def render(scene: SynthScene, *, rng: np.random.Generator | None = None, frames=None):
    """Render the scene's frames.

    Parameters
    ----------
    scene : SynthScene
    rng : numpy.random.Generator, optional
        Source of all randomness (reflection positions, caustics, flicker, noise); the
        geometry does not depend on it. Default ``np.random.default_rng(0)``.
    frames : iterable of int, optional
        Subset of frame indices (the random stream still advances per frame, so frame k
        is the same whether rendered alone or in sequence).

    Yields
    ------
    frame_idx : int
    frame : ndarray of shape (height_px, width_px, 3), uint8, RGB
    """
    validate_scene(scene)
    rng = np.random.default_rng(0) if rng is None else rng
    geo = geometry(scene)
    # static parts first, drawn from rng, so they do not depend on the frame subset
    still = _static_scene(scene, rng)
    wanted = None if frames is None else set(int(f) for f in frames)
    last = scene.n_frames - 1 if wanted is None else min(max(wanted), scene.n_frames - 1)
    for k in range(last + 1):
        gain = 1.0 + scene.flicker * rng.standard_normal() if scene.flicker > 0 else 1.0
        noise_seed = rng.integers(2**63)
        if wanted is not None and k not in wanted:
            continue
        img = _shutter(scene, geo, still, field_time_s(scene, k, "top"))
        if scene.interlace != "none":
            # the bottom field's rows were exposed half a frame apart from the top's
            img[1::2] = _shutter(scene, geo, still, field_time_s(scene, k, "bottom"))[1::2]
        yield k, _camera_frame(scene, img, gain, noise_seed, k)


# == truth ==================================================================================
def field_time_s(scene: SynthScene, frame_idx: int, field: str) -> float:
    """Exposure time (s) of a field ('top' = even rows, 'bottom' = odd rows) of a frame.

    Progressive video (``interlace='none'``): both are ``frame_idx / fps``. Interlaced:
    the first field (``'top-first'`` or ``'bottom-first'``, NTSC DV's order) at
    ``frame_idx / fps``, the second half a frame later.
    """
    t = frame_idx / scene.fps
    first = {"none": field, "top-first": "top", "bottom-first": "bottom"}[scene.interlace]
    return t if field == first else t + 0.5 / scene.fps


def truth(scene: SynthScene, *, field: str | None = None) -> pd.DataFrame:
    """Exact keypoints per frame, in points.csv columns (pixel coordinates).

    With ``field='top'`` or ``'bottom'``: the truth of that field of every frame (as read
    by ``open_video(..., field=...)``): at the field's exposure time (`field_time_s`), y
    in field rows (frame row ``2 j`` or ``2 j + 1`` is field row ``j``) and ``width_px``
    in field pixels. ``time_s`` stays ``frame / fps``, as a tracker reports it. Without
    ``field``: frame coordinates, at the first field's (the frame's) time.

    ``head`` = snout tip, ``tail`` = tail tip (middle of the fin's trailing edge, on the
    midline), ``mid`` = midline point at the widest cross-section, ``width_px`` = body
    width there perpendicular to the midline, as the length in image pixels of that
    cross-section (with square pixels ``body_width_m * px_per_m``; with non-square ones
    it depends on the direction, as `fishtrack.kinematics.calibration` expects).
    ``source='auto'``, ``quality=1``. Points outside the frame keep their true coordinates.
    Extra columns: ``heading_rad`` (world, of the body axis at mid), ``head_lateral_m``,
    ``tail_lateral_m`` (relative to the swimming path, positive left), ``in_view_frac``
    (fraction of outline vertices inside the frame).
    """
    if field not in (None, "top", "bottom"):
        raise UsageError(f"Invalid field '{field}'. Must be one of: top, bottom (or none)")
    geo = geometry(scene)
    L = scene.body_length_m
    s_key = np.array([0.0, geo.widest_s_m, L, geo.widest_s_m - 1e-4, geo.widest_s_m + 1e-4])
    row_scale = 1.0 if field is None else 2.0
    rows = []
    for k in range(scene.n_frames):
        t = k / scene.fps if field is None else field_time_s(scene, k, field)
        x, y, h = _midline_world(scene, geo, t, s_m=s_key)
        X, Y = _to_px(scene, geo, x[:3], y[:3], t)
        if field is not None:
            Y = (Y - (field == "bottom")) / 2.0
        heading = math.atan2(y[3] - y[4], x[3] - x[4])  # the midline's direction at mid
        body, fin = _outline_px(scene, geo, t, n=60)
        pts = body if fin is None else np.vstack([body, fin])
        inside = ((pts[:, 0] >= -0.5) & (pts[:, 0] <= scene.width_px - 0.5)
                  & (pts[:, 1] >= -0.5) & (pts[:, 1] <= scene.height_px - 0.5))
        lat = h[[0, 2]]
        # the cross-section is perpendicular to the midline in metres; its length in image
        # pixels stretches with the pixel aspect (x pixels are pixel_aspect heights wide)
        width_px = scene.body_width_m * geo.px_per_m * math.hypot(math.sin(heading) / scene.pixel_aspect,
                                                                   math.cos(heading) / row_scale)
        rows.append((k, k / scene.fps, X[0], Y[0], X[1], Y[1], X[2], Y[2], width_px, "auto", 1.0,
                     heading, lat[0], lat[1], float(inside.mean())))
    columns = list(POINT_COLUMNS) + ["heading_rad", "head_lateral_m", "tail_lateral_m", "in_view_frac"]
    return pd.DataFrame(rows, columns=columns)


def _body_wave_truth(scene: SynthScene) -> dict:
    """The wave h = A(s) sin(k s - 2 pi f t): it runs backwards along the body at f * wavelength."""
    wavelength_m = scene.wavelength_bl * scene.body_length_m
    return {"wavelength_m": wavelength_m, "body_wavelength_m": wavelength_m, "body_wavelength_bl": scene.wavelength_bl,
            "body_wave_speed_m_per_s": scene.tail_beat_hz * wavelength_m,
            "body_wave_speed_bl_per_s": scene.tail_beat_hz * scene.wavelength_bl}


def truth_summary(scene: SynthScene) -> dict:
    """The true kinematics of a scene (contract-style keys, SI units, plus px).

    Amplitudes are measured on the true midline over one beat cycle (720 samples), as
    lateral displacement from the swimming path (positive to the fish's left):
    ``tail_amplitude_m`` half the peak-to-peak excursion of the tail tip (close to, but
    because the midline is inextensible slightly below, the envelope's A(L)),
    ``tail_h1_m`` / ``tail_h2_m`` its mean peak excursions to the right / left of the
    body's neutral axis line (Table 5.1; H2 > H1 for a positive bias; see
    `axis_deflections`: the line through the beat-free mid along the beat-free
    mid -> snout direction, the definition `fishtrack.kinematics.analysis` measures),
    ``tail_mean_offset_m`` the tail's mean offset from that line, ``head_amplitude_m``
    half the snout's peak-to-peak excursion, and
    ``head_tail_phase_deg`` the phase of the fundamental by which the tail lags the head,
    wrapped to (-180, 180] (nominally k L = 360 / wavelength_bl degrees).
    ``swimming_speed_m_per_s``: the speed through the water, which moves against the
    heading at ``flow_speed_m_per_s``: the steady ground speed plus the flow's.
    ``px`` versions are in pixel-height units (times ``px_per_m``).
    """
    geo = geometry(scene)
    L = scene.body_length_m
    ppm = geo.px_per_m
    # measured on the true (inextensible) midline over one beat cycle, 720 samples
    n_cyc = 720
    times = scene.still_s + np.arange(n_cyc) / (n_cyc * scene.tail_beat_hz)
    lat = np.array([_midline_world(scene, geo, float(t), s_m=np.array([0.0, L]))[2] for t in times])
    head_lat, tail_lat = lat[:, 0], lat[:, 1]
    head_amp = 0.5 * float(np.ptp(head_lat))
    tail_amp = 0.5 * float(np.ptp(tail_lat))
    # H1 / H2 from the body's neutral axis line (see `axis_deflections`), cycle by cycle
    h1, h2, axis_mean = axis_deflections(scene, geo)
    w = 2 * np.pi * scene.tail_beat_hz
    phase = {}
    for key, y in (("head", head_lat), ("tail", tail_lat)):
        c = np.sum(y * np.exp(-1j * w * times))  # fundamental Fourier coefficient
        phase[key] = np.angle(c)
    lag = math.degrees(phase["head"] - phase["tail"]) % 360.0  # > 0: the tail lags
    lag_wrapped = lag - 360.0 if lag > 180.0 else lag
    duration = (scene.n_frames - 1) / scene.fps
    if scene.path == "arrays":
        t = np.asarray(scene.path_time_s)
        x, y = np.asarray(scene.path_x_m), np.asarray(scene.path_y_m)
        dist_samples = np.concatenate([[0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
        tt = np.linspace(0, duration, scene.n_frames)
        dist = float(np.interp(duration, t, dist_samples))
        speed = np.gradient(np.interp(tt, t, dist_samples), tt) if scene.n_frames > 2 else np.array([np.nan])
        steady = float(np.median(speed[len(speed) // 2:]))
        radius = float("nan")
    else:
        dist = float(arc_length_travelled(scene, duration))
        steady = scene.speed_m_per_s
        radius = {"straight": float("inf"), "arc": abs(scene.turn_radius_m)}.get(scene.path, float("nan"))
    tr = truth(scene)
    full = int((tr["in_view_frac"] >= 1.0).sum())
    return {
        "fps": scene.fps,
        "n_frames": scene.n_frames,
        "duration_s": duration,
        "px_per_m": ppm,
        "pixel_aspect": scene.pixel_aspect,
        "body_length_m": L,
        "body_length_px": L * ppm,
        "body_width_m": scene.body_width_m,
        "width_px": scene.body_width_m * ppm,
        "tail_beat_hz": scene.tail_beat_hz,
        "tail_amplitude_m": tail_amp,
        "tail_amplitude_px": tail_amp * ppm,
        "tail_h1_m": h1,
        "tail_h2_m": h2,
        "tail_h1_px": h1 * ppm,
        "tail_h2_px": h2 * ppm,
        "tail_offset_m": geo.tail_offset_m,
        "tail_mean_offset_m": axis_mean,
        "head_amplitude_m": head_amp,
        "head_amplitude_px": head_amp * ppm,
        "head_tail_phase_deg": lag_wrapped,
        "head_tail_phase_nominal_deg": 360.0 / scene.wavelength_bl,  # k L of the wave
        **_body_wave_truth(scene),
        "bias": scene.bias,
        "path": scene.path,
        "path_radius_m": radius,
        "turn_radius_m": radius,
        "turn_radius_bl": radius / L,
        "turn_direction": ("ccw" if scene.turn_radius_m > 0 else "cw") if scene.path == "arc" else None,
        "steady_speed_m_per_s": steady,
        "steady_speed_bl_per_s": steady / L,
        "flow_speed_m_per_s": scene.flow_speed_m_per_s,
        "swimming_speed_m_per_s": steady + scene.flow_speed_m_per_s,
        "swimming_speed_bl_per_s": (steady + scene.flow_speed_m_per_s) / L,
        "ramp_s": scene.ramp_s,
        "still_s": scene.still_s,
        "distance_m": dist,
        "curvature_per_m": (1 / scene.turn_radius_m if scene.path == "arc" else 0.0 if scene.path == "straight"
                            else float("nan")),
        "world_offset_m": list(geo.offset_m),
        "n_frames_fully_in_view": full,
        "n_frames_partly_in_view": int(((tr["in_view_frac"] > 0) & (tr["in_view_frac"] < 1)).sum()),
        "n_frames_out_of_view": int((tr["in_view_frac"] <= 0).sum()),
    }


def scene_to_dict(scene: SynthScene) -> dict:
    """The scene's options as plain JSON-able values (trajectory arrays as lists)."""
    out = {}
    for f in dataclasses.fields(scene):
        v = getattr(scene, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out
