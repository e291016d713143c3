"""Saving matplotlib figures to files, atomically (the only place figures touch disk)."""
from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

from fishtrack.io.tables import write_bytes

#: Resolution of saved PNGs [dots per inch]: publication quality at the figures' size.
DEFAULT_DPI = 300


@dataclass(frozen=True)
class SavedFigure:
    """Where a figure went, and its PNG bytes (for inlining into a self-contained page).

    Attributes
    ----------
    png : Path
    svg : Path or None
    png_bytes : bytes
    width_px, height_px : int
        Pixel size of the PNG.
    """

    png: Path
    svg: Path | None
    png_bytes: bytes
    width_px: int
    height_px: int


def render_figure(fig, *, fmt: str = "png", dpi: int = DEFAULT_DPI) -> bytes:
    """A figure encoded as PNG or SVG bytes, in memory."""
    buffer = io.BytesIO()
    metadata = {"Software": None} if fmt == "png" else {"Date": None}
    fig.savefig(buffer, format=fmt, dpi=dpi, metadata=metadata)
    return buffer.getvalue()


def save_figure(fig, path_png, *, svg: bool = False, dpi: int = DEFAULT_DPI) -> SavedFigure:
    """Write `fig` as PNG (and SVG beside it when `svg`), each file atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path_png : str or Path
        The PNG's path; the SVG gets the same stem.
    svg : bool
    dpi : int
        PNG resolution [dots per inch].
    """
    path_png = Path(path_png)
    png = render_figure(fig, fmt="png", dpi=dpi)
    write_bytes(png, path_png)
    svg_path = None
    if svg:
        svg_path = write_bytes(render_figure(fig, fmt="svg", dpi=dpi), path_png.with_suffix(".svg"))
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    return SavedFigure(png=path_png, svg=svg_path, png_bytes=png, width_px=width, height_px=height)
