"""PIQP (a proximal interior-point QP solver) behind the small part of OSQP's interface that the MPC uses.

Why an interior-point option: OSQP is a first-order (ADMM) method; on the MPC's hard steps — a squeeze between a
stopped car and the road edge where both constraints are active with multipliers near the slack penalty, or
the ``reference`` side rule's trial of the wrong side of a stopped car — it needs 500-4000 iterations
(10-80 ms), whatever its rho, scaling or warm start (docs/mpc.md). An interior-point method converges in a
number of iterations that hardly depends on the conditioning: 12-22 on the same QPs, ~1-2 ms. PIQP is an
optional dependency (``pip install 'afsp[piqp]'``); ``MPCConfig.qp_solver = "osqp"`` stays the default.

The MPC's QP is ``l <= A x <= u`` with equality rows first (the initial state and the dynamics, ``l == u``);
PIQP takes those as ``A_eq x = b``, the rows that bound one variable (input bounds, ``s >= 0``) as PIQP's own
variable bounds (cheaper in an interior-point method than rows of G) and the rest as ``h_l <= G x <= h_u``. The
sparsity patterns never change, so :meth:`PiqpQP.update` only writes new values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from afsp.control.osqp_guard import SolverDataError

_FREE = 1e6
"""A row with both bounds infinite (an unused obstacle slot, the road rows without a road) gets this finite lower
bound: PIQP warns on stderr at every update about such rows, and any bound this far from the QP's deviations
(metres, radians) is never active."""


@dataclass(slots=True)
class _Info:
    status: str
    status_val: object
    iter: int
    obj_val: float


@dataclass(slots=True)
class _Result:
    x: np.ndarray | None
    info: _Info


def _split_order(matrix: sp.csc_matrix, rows: slice) -> tuple[sp.csc_matrix, np.ndarray]:
    """The rows ``rows`` of a CSC pattern as their own CSC matrix, and ``order`` with ``sub.data =
    data[order]`` for any value array ``data`` of the full pattern."""
    tagged = matrix.copy()
    tagged.data = np.arange(1, matrix.nnz + 1, dtype=float)
    sub = sp.csc_matrix(tagged[rows])
    sub.sort_indices()
    return sub, sub.data.astype(np.int64) - 1


class PiqpQP:
    """``update(q, l, u, Px, Ax)`` / ``solve()`` on fixed patterns, with OSQP-like results.

    ``p_upper`` is P's upper triangle (CSC, as OSQP takes it), ``a`` the constraint matrix whose first ``n_eq``
    rows are equalities; ``box_rows`` are rows of ``a`` with a single coefficient 1 on the variable
    ``box_cols`` (same length), passed to PIQP as variable bounds. A solved QP reports OSQP's ``OSQP_SOLVED``
    status value (so the MPC's acceptance rule is the solver's own), anything else PIQP's status.
    """

    def __init__(self, p_upper: sp.csc_matrix, a: sp.csc_matrix, n_eq: int, box_rows: np.ndarray,
                 box_cols: np.ndarray, *, eps_abs: float, eps_rel: float, max_iter: int) -> None:
        try:
            import piqp
        except ImportError:  # pragma: no cover - depends on the environment
            raise ValueError("MPCConfig.qp_solver: 'piqp' needs the piqp package (pip install 'afsp[piqp]')") \
                from None
        self._piqp = piqp
        n = p_upper.shape[0]
        tagged = p_upper.copy()
        tagged.data = np.arange(1, p_upper.nnz + 1, dtype=float)
        full = sp.csc_matrix(tagged + sp.triu(tagged, k=1).T)  # the strict upper part mirrored: no overlaps
        full.sort_indices()
        self._p_full, self._p_order = full, full.data.astype(np.int64) - 1
        self._a_eq, self._eq_order = _split_order(a, slice(0, n_eq))
        self._box_rows, self._box_cols = np.asarray(box_rows, dtype=np.intp), np.asarray(box_cols, dtype=np.intp)
        rows = np.setdiff1d(np.arange(n_eq, a.shape[0]), self._box_rows)
        self._g_rows = rows
        self._g, self._g_order = _split_order(a, rows)
        self._n, self._n_eq = n, n_eq
        self._solver = None
        self._eps_abs, self._eps_rel, self._max_iter = eps_abs, eps_rel, max_iter

    def update(self, *, q: np.ndarray, l: np.ndarray, u: np.ndarray, Px: np.ndarray,  # noqa: E741
               Ax: np.ndarray) -> None:  # noqa: N803 - OSQP's names
        for name, values in (("q", q), ("Px", Px), ("Ax", Ax)):
            if not np.all(np.isfinite(values)):
                raise SolverDataError(f"piqp update: non-finite {name}")
        if not np.all(l <= u):
            raise SolverDataError("piqp update: a lower bound above its upper bound (or NaN)")
        self._p_full.data[:] = Px[self._p_order]
        self._a_eq.data[:] = Ax[self._eq_order]
        self._g.data[:] = Ax[self._g_order]
        b = np.ascontiguousarray(l[: self._n_eq])
        h_l, h_u = l[self._g_rows], u[self._g_rows]
        h_l[np.isneginf(h_l) & np.isposinf(h_u)] = -_FREE
        x_l, x_u = np.full(self._n, -np.inf), np.full(self._n, np.inf)
        x_l[self._box_cols], x_u[self._box_cols] = l[self._box_rows], u[self._box_rows]
        if self._solver is None:
            self._solver = self._piqp.SparseSolver()
            st = self._solver.settings
            st.verbose, st.eps_abs, st.eps_rel, st.max_iter = False, self._eps_abs, self._eps_rel, self._max_iter
            st.num_threads = 1  # a 300-variable QP: threads cost more than they give, and runs go in parallel
            self._solver.setup(self._p_full, q, self._a_eq, b, self._g, h_l, h_u, x_l, x_u)
        else:
            self._solver.update(P=self._p_full, c=q, A=self._a_eq, b=b, G=self._g, h_l=h_l, h_u=h_u, x_l=x_l, x_u=x_u)

    def warm_start(self, **_: object) -> None:
        """Interior-point iterations start from their own central point: nothing to warm-start."""

    def solve(self, raise_error: bool = False) -> _Result:  # noqa: ARG002 - OSQP's signature
        status = self._solver.solve()
        res = self._solver.result
        solved = status == self._piqp.Status.PIQP_SOLVED
        x = np.array(res.x, dtype=float) if solved else None
        value = osqp.SolverStatus.OSQP_SOLVED if solved else status
        text = "solved" if solved else f"piqp: {status.name}"
        return _Result(x, _Info(text, value, int(res.info.iter), float(res.info.primal_obj)))
