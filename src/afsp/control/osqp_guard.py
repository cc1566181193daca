"""OSQP without its error messages on stdout, and with its refused updates counted as failures.

OSQP prints errors whatever ``verbose`` says (``ERROR in osqp_update_data_vec``
for lower bounds above upper ones, ``new KKT matrix is not quasidefinite`` when huge states break the
factorisation), and the Python wrapper's ``update`` drops the exit flag: the next ``solve`` then answers for
the *previous* data and reports success. Two guards:

* :func:`checked_update` refuses non-finite data and lower bounds above upper ones before OSQP sees them,
  passes the rest to the solver and raises :class:`SolverDataError` on a non-zero exit flag, so the caller's
  exception path counts a failure and uses its fallback;
* :func:`solver_output_to_stderr` points ``sys.stdout`` at stderr while OSQP runs (its Python extension prints
  through ``PySys_WriteStdout``, i.e. ``sys.stdout``), so anything it still prints never lands in ``--json``
  output. The swap lasts one update or one solve: text another thread prints in that window goes to stderr.
"""

from __future__ import annotations

import sys
import threading

import numpy as np

_INFINITY: dict[object, float] = {}
"""OSQP's infinity per algebra (a constant of the extension)."""


class SolverDataError(RuntimeError):
    """OSQP refused (or would refuse) a data update."""


_lock = threading.Lock()
_depth = 0
_saved_stdout: object = None


class _StdoutToStderr:
    """The swap of :func:`solver_output_to_stderr` (a class: it runs twice per MPC pass, where a generator-based
    context manager's set-up was a few microseconds each time)."""

    __slots__ = ()

    def __enter__(self) -> None:
        global _depth, _saved_stdout
        with _lock:
            if _depth == 0:
                _saved_stdout, sys.stdout = sys.stdout, sys.stderr
            _depth += 1

    def __exit__(self, *exc: object) -> None:
        global _depth, _saved_stdout
        with _lock:
            _depth -= 1
            if _depth == 0:
                sys.stdout, _saved_stdout = _saved_stdout, None


_SWAP = _StdoutToStderr()


def solver_output_to_stderr() -> _StdoutToStderr:
    """Send what OSQP prints to stderr for the duration of a ``with`` block (module docstring). Nested and
    concurrent uses share one swap, so the last one out puts the real stdout back."""
    return _SWAP


def checked_update(solver: object, *, q: np.ndarray, l: np.ndarray, u: np.ndarray,  # noqa: E741
                   Px: np.ndarray, Ax: np.ndarray) -> None:  # noqa: N803 - OSQP's names
    """``solver.update(q=, l=, u=, Px=, Ax=)`` that fails loudly instead of silently (module docstring)."""
    algebra = getattr(solver, "algebra", None)
    infinity = _INFINITY.get(algebra)
    if infinity is None:  # the wrapper imports its extension module on every ``constant`` call
        infinity = _INFINITY[algebra] = solver.constant("OSQP_INFTY")  # type: ignore[attr-defined]
    l, u = np.maximum(l, -infinity), np.minimum(u, infinity)  # noqa: E741 - as OSQP's own update does
    for name, values in (("q", q), ("Px", Px), ("Ax", Ax)):
        if not np.isfinite(values).all():
            raise SolverDataError(f"osqp update: non-finite {name}")
    if not (l <= u).all():  # also false for NaN bounds
        raise SolverDataError("osqp update: a lower bound above its upper bound (or NaN)")
    ext = getattr(solver, "_solver", None)
    with solver_output_to_stderr():
        if ext is None or not hasattr(ext, "update_data_vec"):  # another wrapper version: no exit flags
            solver.update(q=q, l=l, u=u, Px=Px, Ax=Ax)  # type: ignore[attr-defined]
            return
        flags = (ext.update_data_vec(q=q, l=l, u=u), ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None))
    if any(flags):
        raise SolverDataError(f"osqp update refused (exit flags {flags[0]}, {flags[1]})")
