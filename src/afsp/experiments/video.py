"""Animated GIFs of closed-loop runs (imageio), each frame under a header: which stack, the time, a legend."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from afsp.sim.view import EGO_RGB, VEHICLE_RGB, marker_polygon, prop_style

REFERENCE_RGB = (40, 110, 255)
PREDICTION_RGB = (230, 40, 40)
"""The overlay colours of the closed loop's recorded frames (reference s*, MPC prediction)."""
HEADER_PX = 48


def write_gif(frames: Sequence[np.ndarray], path: Path, fps: float = 5.0, title: str | None = None,
              times: Sequence[float] | None = None, notes: Sequence[str | None] | None = None,
              categories: Sequence[str] = (), overlays: bool = True) -> Path:
    """Write RGB frames as a looping GIF. With ``title`` every frame gets a header: the title, ``times[k]``
    [s], ``notes[k]`` and a legend of the overlays (unless ``overlays`` is False: frames of a run the MPC did not
    drive), the ego, vehicles and the prop ``categories`` shown."""
    if not frames:
        raise ValueError("write_gif: no frames to write (run with frame recording on)")
    if title is not None:
        frames = [_with_header(frame, title, None if times is None else times[k],
                               None if notes is None else notes[k], categories, overlays)
                  for k, frame in enumerate(frames)]
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path


def write_run_gif(trace, path: Path, fps: float = 5.0) -> Path:
    """The GIF of a recorded run (``RunConfig(record_frames=True)``), titled with its stack and scenario."""
    from afsp.experiments.plots import METHOD_NAMES
    from afsp.scenario.categories import ObjectKind

    config, frames = trace.config, trace.frames
    every = config.frame_every
    times = [float(trace.t[min(k * every, len(trace.t) - 1)] - trace.t[0]) for k in range(len(frames) - 1)]
    times.append(float(trace.t[-1] - trace.t[0]))
    # The loop records the last frame after its last step, with that step's reference and prediction.
    end = "goal reached" if trace.reached_goal else ("collision" if trace.collided else "time limit")
    notes: list[str | None] = [None] * (len(frames) - 1) + [f"{end}; end of run"]
    props = [o.category for o in trace.scenario.obstacles if o.kind is not ObjectKind.VEHICLE]
    title = f"{METHOD_NAMES.get(trace.stack, trace.stack)} on {trace.scenario.name}, seed {config.seed}"
    return write_gif(frames, path, fps, title=title, times=times, notes=notes, categories=props)


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow < 10.1 has one bitmap size
        return ImageFont.load_default()


def _with_header(frame: np.ndarray, title: str, t: float | None, note: str | None,
                 categories: Sequence[str], overlays: bool = True) -> np.ndarray:
    height, width = frame.shape[:2]
    canvas = Image.new("RGB", (width, height + HEADER_PX), (255, 255, 255))
    canvas.paste(Image.fromarray(frame), (0, HEADER_PX))
    draw = ImageDraw.Draw(canvas)
    big, small = _font(16), _font(12)
    stamp = "" if t is None else f"   t = {t:5.1f} s"
    draw.text((8, 4), title + stamp, fill=(0, 0, 0), font=big)
    if note:
        draw.text((8, 26), note, fill=(120, 0, 0), font=small)
    _legend(draw, width, small, categories, overlays)
    return np.asarray(canvas, dtype=np.uint8)


def _legend(draw: ImageDraw.ImageDraw, width: int, font, categories: Sequence[str], overlays: bool = True) -> None:
    """Right-aligned, two rows: the overlays on top (when drawn), the objects below."""
    lines = [("line", REFERENCE_RGB, "reference s*"), ("line", PREDICTION_RGB, "MPC prediction (3 s)")]
    rows = [lines if overlays else [], [("box", EGO_RGB, "ego"), ("box", VEHICLE_RGB, "vehicle")]]
    seen = []
    for category in categories:
        style = prop_style(category)
        if style not in seen:
            seen.append(style)
            rows[1].append((style.shape, style.rgb, style.label))
    for row_index, items in enumerate(rows):
        y = 8 + 20 * row_index
        x = width - 8
        for kind, rgb, label in reversed(items):
            x -= int(draw.textlength(label, font=font))
            draw.text((x, y - 1), label, fill=(0, 0, 0), font=font)
            x -= 26
            if kind == "line":
                draw.line((x, y + 6, x + 20, y + 6), fill=rgb, width=3)
            elif kind == "box":
                draw.rectangle((x + 2, y + 1, x + 20, y + 11), fill=rgb, outline=(0, 0, 0))
            else:
                draw.polygon(marker_polygon(kind, x + 11, y + 6, 6), fill=rgb, outline=(0, 0, 0))
            x -= 14
