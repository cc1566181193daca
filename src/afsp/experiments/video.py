"""Animated GIFs of closed-loop runs (imageio)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def write_gif(frames: Sequence[np.ndarray], path: Path, fps: float = 5.0) -> Path:
    """Write RGB frames as a looping GIF."""
    if not frames:
        raise ValueError("write_gif: no frames to write (run with frame recording on)")
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path
