"""The reference trajectory a stack hands the controller: samples along the road with named columns.

A :class:`Reference` is N ≥ 2 samples in the world frame — ``x`` [m], ``y`` [m], ``heading`` ψ [rad],
``curvature`` κ [1/m] and ``speed`` v [m/s] — plus where it came from (``source``: ``lane``, ``astar``,
``afsp``, ``blend``, a user's stack name, …) and the simulated time of the observation it was planned from
(``observed_at``, None for one made on the spot). It is immutable: its columns are read-only views, so a
reference that several consumers share (the runtime, the MPC, the record) cannot be changed by one of them.

Vectorised consumers (the MPC's horizon sampling, the blend) read all columns at once with :meth:`as_array`,
the (N, 5) array in the column order above; the JSON form (``to_json``) is the same rows, which is what
``afsp plan --json`` prints as ``reference``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

COLUMNS = ("x", "y", "heading", "curvature", "speed")
"""Column order of :meth:`Reference.as_array` and of the JSON rows."""


class Reference:
    """A reference trajectory (module docstring)."""

    __slots__ = ("_samples", "source", "observed_at")

    def __init__(self, samples: np.ndarray | Sequence[Sequence[float]], source: str = "planner",
                 observed_at: float | None = None) -> None:
        array = np.array(samples, dtype=float)
        if array.ndim != 2 or array.shape[1] != len(COLUMNS) or array.shape[0] < 2:
            raise ValueError(f"reference: expected N >= 2 samples of ({', '.join(COLUMNS)}), "
                             f"got an array of shape {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError("reference: expected finite samples (a NaN or inf reached the reference)")
        if observed_at is not None and not math.isfinite(observed_at):
            raise ValueError(f"reference.observed_at: expected a finite time [s], got {observed_at!r}")
        array.setflags(write=False)
        self._samples = array
        self.source = source
        self.observed_at = observed_at

    @classmethod
    def from_columns(cls, x, y, heading, curvature, speed, source: str = "planner",
                     observed_at: float | None = None) -> Reference:
        columns = [np.broadcast_to(np.asarray(c, dtype=float), np.shape(x)) for c in (x, y, heading, curvature,
                                                                                     speed)]
        return cls(np.column_stack(columns), source, observed_at)

    @property
    def x(self) -> np.ndarray:
        return self._samples[:, 0]

    @property
    def y(self) -> np.ndarray:
        return self._samples[:, 1]

    @property
    def heading(self) -> np.ndarray:
        return self._samples[:, 2]

    @property
    def curvature(self) -> np.ndarray:
        return self._samples[:, 3]

    @property
    def speed(self) -> np.ndarray:
        return self._samples[:, 4]

    def __len__(self) -> int:
        return len(self._samples)

    def as_array(self) -> np.ndarray:
        """The (N, 5) read-only array of all columns, in :data:`COLUMNS` order."""
        return self._samples

    def stamped(self, *, source: str | None = None, observed_at: float | None = None) -> Reference:
        """The same samples with another source and/or observation time (no copy)."""
        out = object.__new__(Reference)
        out._samples = self._samples
        out.source = self.source if source is None else source
        out.observed_at = self.observed_at if observed_at is None else observed_at
        return out

    def to_json(self, decimals: int = 4) -> list[list[float]]:
        return np.round(self._samples, decimals).tolist()

    def __repr__(self) -> str:
        return (f"Reference({len(self)} samples, x {self.x[0]:.1f}..{self.x[-1]:.1f} m, source={self.source!r}, "
                f"observed_at={self.observed_at!r})")
