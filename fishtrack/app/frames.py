"""Commands on a video's frames: ``fishtrack info`` and ``fishtrack edges``."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from fishtrack.config import SelectionConfig
from fishtrack.errors import UsageError, VideoError
from fishtrack.legacy import edges as edges_mod
from fishtrack.video.reader import VideoInfo, open_video, rgb_to_gray, write_image


def run_info(video, *, fps=None, field=None) -> VideoInfo:
    """`VideoInfo` of a video or image sequence, its frame count found by decoding."""
    with open_video(video, fps=fps, field=field) as v:
        return v.info(exact=True)



def run_edges(video, *, frame_idx: int, out, sigma: float = 2.0, threshold=None, fps=None,
              trajectory_map: bool = False, selection: SelectionConfig | None = None,
              field: str | None = None) -> Path:
    """MATLAB ``edge(I, 'log')`` of one frame, or the 2007 trajectory map, as a PNG.

    One frame: edges white (255) on black (0). The 2007 script displayed
    ``imshow(~BW1)``, black on white; invert the PNG to compare.
    Trajectory map (``trajectory_map=True``): the per-pixel count of edge frames over
    the selection (the script's ``imlincomb`` sum), scaled so the largest count is 255.
    """
    sigma = edges_mod._check_sigma(sigma)
    with open_video(video, fps=fps if selection is None or selection.fps is None else selection.fps,
                    field=field) as v:
        if trajectory_map:
            sel = selection or SelectionConfig()
            maps = (edges_mod.log_edges(rgb_to_gray(frame), sigma=sigma, threshold=threshold)[0]
                    for _, frame in v.iter_frames(start=sel.start, end=sel.end, step=sel.step))
            counts = edges_mod.trajectory_map(maps)
            peak = counts.max()
            image = np.round(255.0 * counts / peak).astype(np.uint8) if peak > 0 else counts.astype(np.uint8)
        else:
            if frame_idx is None or int(frame_idx) != frame_idx or frame_idx < 0:
                raise UsageError(f"--frame must be a frame index >= 0, but got {frame_idx}")
            try:
                frame = v.read_frame(frame_idx)
            except VideoError:
                n = v.count_frames()
                if frame_idx >= n and v.info(exact=False).container_n_frames <= n:
                    raise UsageError(f"--frame {frame_idx} is past the last frame of '{video}' "
                                     f"(it has {n} frames, 0 to {n - 1})") from None
                raise  # truncated or damaged: the decoder's message says where it stopped
            edge_map, _ = edges_mod.log_edges(rgb_to_gray(frame), sigma=sigma, threshold=threshold)
            image = edge_map.astype(np.uint8) * 255
    return write_image(out, image)
