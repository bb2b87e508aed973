r"""The banded KKT solve of mpc-qp in parametric form: a plan as a matrix times nine numbers.

In steady following the QP of two consecutive steps differs only in its data: the
grid, P, the bounds and the active set stay the same, and what changes is the
observation ``(gap0, v0, a0, v_l, a_l)``. For a fixed active set the KKT system is
linear, and its right-hand side is affine in

.. math::

    \theta = (1,\ g_0,\ v_0,\ a_0,\ v_l,\ a_l,\ v_l^2,\ v_l a_l,\ a_l^2)

as long as the leader's predicted kinematics are linear in ``(v_l, a_l)``, i.e. no
phase change of the prediction depends on them. A leader braking to a stop inside
the horizon is the case that is not (its stop time is ``v_l / -a_l``); for a fixed
stage the stop lies in it is linear in ``(v_l, a_l, x_stop)``, the stop's distance,
and such a map (regime ``STOP + k``, ``k`` the moving stage ends) has ``x_stop`` as a
tenth parameter. The stage moves one back each step, so these maps are built from
the preparation's answer for the next step (``prepare_maps``). The quadratic terms
come from the target headway ``S(v_l, v_l)`` of Eq. 12 at the predicted leader
speeds.

So the optimum of the QP for that active set, its constraint rows, its dual and
the optimality conditions are all ``W theta`` for one matrix ``W`` computed from
the cached banded LU factors (nine triangular solves, once). A step then costs one
small matrix-vector product and one maximum: the plan is accepted only when every
check row is non-positive, and these rows are exactly the banded path's optimality
conditions (every QP row within 1e-7, active bounds' multipliers of the right sign
within 1e-9), so an accepted plan is the QP's optimum as before, to rounding.
Anything else (a check fails, a bound or the grid changed, a stage end just short of
the leader's stop) goes to the banded path, which finds the new active set.

The per-step cost is linear in N (``W`` has ``O(N)`` rows and nine columns, ten in a stop regime).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from scipy.linalg.lapack import dgbtrs

from mpc_acc.controllers.common.prediction import STOP_TOL, leader_state
from mpc_acc.controllers.mpc_qp.certificate import DUAL_TOL, ROW_TOL

if TYPE_CHECKING:
    from mpc_acc.controllers.mpc_qp.banded_layout import BandedLayout
    from mpc_acc.controllers.mpc_qp.data import StepData

try:  # scipy's compiled CSC kernel for a block of vectors (private, stable for years)
    from scipy.sparse._sparsetools import csc_matvecs as _csc_matvecs
except ImportError:  # pragma: no cover
    _csc_matvecs = None

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["DUAL_TOL", "ROW_TOL", "STOP", "THETA", "Factors", "ParametricMap", "build", "prediction_basis", "regime",
           "stop_distance", "stop_regime", "theta"]

_F64 = np.float64

#: Names of the parameter vector's entries (``v_l`` is the leader speed floored at 0).
THETA = ("1", "gap0", "v0", "a0", "v_l", "a_l", "v_l^2", "v_l*a_l", "a_l^2")

# The checks' row and multiplier-sign tolerances are the banded path's
# (mpc_acc.controllers.mpc_qp.certificate): ROW_TOL, DUAL_TOL.

PLAIN, CAPPED = 0, 1
STOP = 2
"""Regimes ``STOP + k``: the leader stops inside the horizon, moving at the first ``k`` stage ends
and stopped at the others. Its prediction is then linear in ``(v_l, a_l, x_stop)``, ``x_stop``
the stop's distance (the tenth parameter of such a map's theta)."""


def regime(v: float, a_l: float, t_end: float, t_accel: float, tk: FloatArray | None = None) -> int | None:
    """Which linear form the leader prediction over ``[0, t_end]`` takes, or None.

    Mirrors the branches of :func:`~mpc_acc.controllers.common.prediction.leader_prediction`:
    constant acceleration throughout (``PLAIN``: also a constant-speed leader and a
    braking one that does not stop within ``t_end``), an acceleration phase capped at
    the fixed ``t_accel`` (``CAPPED``), or a stop inside the horizon (None: the stop
    time depends on the data).

    Parameters
    ----------
    v : float
        Leader speed, floored at zero [m/s].
    a_l : float
        Leader acceleration [m/s^2].
    t_end : float
        The last stage-end time of the grid [s].
    t_accel : float
        Longest predicted acceleration phase [s].
    tk : ndarray, optional
        The stage-end times: with them a stop inside the horizon is ``STOP + k``
        (:func:`stop_regime`) instead of None.

    Returns
    -------
    int or None
    """
    if a_l > 0.0:
        return PLAIN if t_end < t_accel else CAPPED
    if a_l < 0.0 and not t_end < v / -a_l - STOP_TOL:
        return None if tk is None else stop_regime(v, a_l, tk)
    return PLAIN


def stop_regime(v: float, a_l: float, tk: FloatArray) -> int | None:
    """``STOP + k`` for a leader braking to a stop (``a_l < 0``), ``k`` its moving stage ends, or None.

    The same comparisons as the stop branch of
    :func:`~mpc_acc.controllers.common.prediction.leader_prediction`: stage end ``j``
    is moving when ``tk[j] < t_stop - STOP_TOL``, and stopped at ``x_stop`` when
    ``tk[j] >= t_stop``. A stage end in between (stopped, but short of ``x_stop``)
    is None.
    """
    t_stop = v / -a_l
    k = int(np.searchsorted(tk, t_stop - STOP_TOL, side="left"))  # tk[j] < t_stop - STOP_TOL for j < k
    if k < tk.size and tk[k] < t_stop:
        return None
    return STOP + k


def stop_distance(v: float, a_l: float) -> float:
    """The stop's distance ``x_stop``: the leader prediction's displacement once it has stopped."""
    return leader_state(v, a_l, math.inf)[0]


def prediction_basis(
    predict: Any, tk: FloatArray, t_accel: float, which: int
) -> tuple[tuple[FloatArray, FloatArray, FloatArray], ...]:
    """The prediction's (x, v, a) per unit leader speed and per unit leader acceleration.

    Within one regime the prediction is linear in ``(v_l, a_l)``; the two unit
    responses are taken from the prediction function itself, so they cannot drift
    from it. In a ``STOP + k`` regime it is linear in ``(v_l, a_l, x_stop)``: the
    constant-acceleration responses at the first ``k`` stage ends, ``x_stop`` and
    rest at the others (a third response).

    Parameters
    ----------
    predict : callable
        ``predict(v_l, a_l, t, t_accel) -> (x, v, a)``.
    tk : ndarray
        Stage-end times [s].
    t_accel : float
        Longest predicted acceleration phase [s].
    which : int
        ``PLAIN``, ``CAPPED`` or ``STOP + k``.

    Returns
    -------
    tuple
        ``((x, v, a) for v_l = 1, a_l = 0), ((x, v, a) for v_l = 0, a_l = 1)``, and
        in a stop regime ``(x, v, a) for x_stop = 1``.
    """
    per_v = predict(1.0, 0.0, tk, t_accel)
    per_a = predict(0.0, 1.0, tk, t_accel if which == CAPPED else math.inf)
    if which < STOP:
        return per_v, per_a
    m = (np.arange(tk.size) < which - STOP).astype(float)  # the moving stage ends
    zero = np.zeros(tk.size)
    return (tuple(m * r for r in per_v), tuple(m * r for r in per_a), (1.0 - m, zero, zero))


def theta(gap0: float, v0: float, a0: float, v: float, a_l: float,
          x_stop: float | None = None) -> tuple[FloatArray, float]:
    """The parameter vector :data:`THETA` of one observation (``v`` floored at 0) and its 1-norm.

    With ``x_stop`` (a stop regime's map, :func:`stop_distance`) it is its tenth entry.
    """
    vv, va, aa = v * v, v * a_l, a_l * a_l
    norm = 1.0 + abs(gap0) + abs(v0) + abs(a0) + abs(v) + abs(a_l) + vv + abs(va) + aa
    # (The dtype given: numpy then skips finding it from the entries, ~0.5 of ~1.1 us.)
    if x_stop is not None:
        return np.array((1.0, gap0, v0, a0, v, a_l, vv, va, aa, x_stop), _F64), norm + abs(x_stop)
    return np.array((1.0, gap0, v0, a0, v, a_l, vv, va, aa), _F64), norm


@dataclass(frozen=True)
class ParametricMap:
    """The banded solve of one (grid, P, bounds, active set, regime) as ``W theta``.

    Attributes
    ----------
    key : tuple
        ``(T_h, n_track, v_q, regime, v_set)`` it was built for.
    Px : ndarray
        The P values it was built for (compared by identity: they come from a cache).
    active : tuple of ndarray
        The active lower and upper bounds (acceleration, speed, jerk rows).
    Wt : ndarray, shape (9, rows)
        ``W`` transposed: the check rows, then the plan's states and jerks, the
        predicted leader speed and acceleration.
    Yt : ndarray, shape (9, m)
        The dual, transposed.
    n_check : int
        Number of check rows (all must be <= 0).
    eq_residual : float
        Largest coefficient of the equality rows' residual ``A z - b`` as a function
        of theta: their residual is at most ``eq_residual * |theta|_1``.
    n, N : int
        Variables and stages of the QP.
    """

    key: tuple[float, int, float, int, float]
    Px: FloatArray
    active: tuple[BoolArray, BoolArray]
    Wt: FloatArray
    Yt: FloatArray
    n_check: int
    eq_residual: float
    n: int
    N: int
    W: FloatArray = field(init=False, repr=False, compare=False)
    """``Wt.T`` (a view, taken once: the transpose costs a view per step otherwise)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "W", self.Wt.T)

    def evaluate(self, th: FloatArray, th_norm: float, nonpositive: Any = None) -> FloatArray | None:
        """``W theta`` when every check row holds (the plan is the QP's optimum), else None.

        Parameters
        ----------
        th : ndarray, shape (9,)
            :func:`theta`.
        th_norm : float
            Its 1-norm (bounds the equality rows' residual).
        nonpositive : callable, optional
            ``nonpositive(x, n)``: whether ``x[:n] <= 0`` everywhere, False at a NaN
            (the compiled test, :func:`~mpc_acc.controllers.mpc_qp.kernels.kernels`);
            numpy's by default. The same decision either way.
        """
        if not self.eq_residual * th_norm <= ROW_TOL:
            return None
        out: FloatArray = self.W.dot(th)
        # NaN anywhere in the checks fails the comparison.
        if nonpositive is not None:
            if not nonpositive(out, self.n_check):
                return None
        elif not float(np.maximum.reduce(out[:self.n_check])) <= 0.0:
            return None
        return out

    def plan(self, out: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(z without slacks, v_l, a_l)`` views of an accepted :meth:`evaluate` result."""
        c, N = self.n_check, self.N
        nz = 3 * (N + 1) + N
        o = c + nz
        return out[c:o], out[o:o + N + 1], out[o + N + 1:o + 2 * N + 2]

    def primal(self, out: FloatArray) -> FloatArray:
        """The whole primal ``z`` of an accepted result (the slacks are zero)."""
        z = np.zeros(self.n)
        z[:3 * (self.N + 1) + self.N] = self.plan(out)[0]
        return z

    def dual(self, th: FloatArray) -> FloatArray:
        """The dual ``y`` of the constraint rows at ``theta``."""
        y: FloatArray = self.Yt.T.dot(th)
        return y


def _matmul(A: Any, X: FloatArray) -> FloatArray:
    """``A @ X`` for a CSC matrix and a dense C-ordered block (scipy's kernel, without its dispatch)."""
    if _csc_matvecs is None:  # pragma: no cover - older/newer scipy layout
        return np.asarray(A @ X, dtype=float)
    m, n = A.shape
    out = np.zeros((m, X.shape[1]))
    _csc_matvecs(m, n, X.shape[1], A.indptr, A.indices, A.data, np.ascontiguousarray(X).ravel(), out.ravel())
    return out


@dataclass(frozen=True)
class Factors:
    """The factorised banded KKT system of one active set, and where its bounds and multipliers sit.

    Attributes
    ----------
    lay : BandedLayout
        The layout the factors belong to (its equality rows, variables and rows).
    lu, piv
        gbtrf factors of its matrix for the active set.
    bound_rows : ndarray
        Every bound row (the order of the active set).
    bound_at : ndarray
        For each bound row, the KKT position of its right-hand side while active: its
        multiplier's row (the multiplier form) or its variable's stationarity row (the
        fixing form of :mod:`~mpc_acc.controllers.mpc_qp.paths.banded`).
    multipliers : callable
        ``multipliers(sol) -> lam``: the bound rows' multipliers (rows) of solutions
        (columns); zero for inactive ones.
    """

    lay: BandedLayout
    lu: FloatArray
    piv: Any
    bound_rows: npt.NDArray[np.intp]
    bound_at: npt.NDArray[np.intp]
    multipliers: Callable[[FloatArray], FloatArray]


def build(
    key: tuple[float, int, float, int, float], Px: FloatArray, active: tuple[BoolArray, BoolArray],
    fac: Factors, step: StepData,
    basis: tuple[tuple[FloatArray, FloatArray, FloatArray], ...],
) -> ParametricMap | None:
    """Build the map from the banded factors of an active set (None if not finite).

    Parameters
    ----------
    key, Px, active
        As in :class:`ParametricMap`.
    fac : Factors
        The factorised system of ``active`` (either form).
    step : StepData
        The step whose banded solve this is: its constraint matrix (this grid's
        values), row bounds (only the constant rows are read: the initial-state and
        gap-dynamics rows are rebuilt here as functions of theta), linear cost (it
        lives on the slacks), layout and headway.
    basis
        :func:`prediction_basis` of the regime on this grid (a stop regime's third
        response is theta's tenth column: the gap dynamics only).
    """
    lay = fac.lay
    A, lb, ub, q, L = step.A, step.lower, step.upper, step.q, step.layout
    N, r_dyn, iu, isg, r_slack = L.N, L.r_dyn, L.iu, L.isg, L.r_slack
    hw = step.headway
    headway = (hw.P, hw.tau_d, hw.quad)
    m, n = A.shape
    nx = 3 * (N + 1)
    (xv, vv, av), (xa, va, aa) = basis[0], basis[1]
    P0, tau_d, s_quad = headway
    k = len(THETA) + len(basis) - 2

    # z_ref(theta): gap0 at k = 0, S(v_l,k) at k >= 1; v_l,k; a_l,k; zero jerks and slacks.
    Z = np.zeros((n, k))
    Z[0, 1] = 1.0
    Z[1:nx:3, 4], Z[1:nx:3, 5] = vv, va
    Z[2:nx:3, 4], Z[2:nx:3, 5] = av, aa
    g = slice(3, nx, 3)
    bv, ba = vv[1:], va[1:]  # v_l,k = v bv + a_l ba
    Z[g, 0] = P0
    Z[g, 4], Z[g, 5] = tau_d * bv, tau_d * ba
    Z[g, 6], Z[g, 7], Z[g, 8] = s_quad * bv * bv, 2.0 * s_quad * bv * ba, s_quad * ba * ba

    # Row bounds of the equality rows as functions of theta.
    eq = lay.eq_rows
    LB = np.zeros((m, k))
    LB[eq, 0] = lb[eq]
    LB[0:3, 0] = 0.0
    LB[0, 1] = LB[1, 2] = LB[2, 3] = 1.0
    gd = slice(r_dyn, r_dyn + 3 * N, 3)  # gap dynamics: the leader's displacement over the stage
    LB[gd, 0] = 0.0
    LB[gd, 4], LB[gd, 5] = xv[1:] - xv[:-1], xa[1:] - xa[:-1]
    if len(basis) > 2:  # a stop regime: the stop's distance in the stage the leader stops in
        xs = basis[2][0]
        LB[gd, 9] = xs[1:] - xs[:-1]

    AZ = _matmul(A, Z)
    R = np.zeros((lay.M, k))
    R[lay.eq_pos] = LB[eq] - AZ[eq]
    lower, upper = active
    br = fac.bound_rows
    act = lower | upper
    if br.size:
        rows_b = br[act]
        val = np.where(upper[act], ub[rows_b], lb[rows_b])
        Rb = -AZ[rows_b]
        Rb[:, 0] += val
        R[fac.bound_at[act]] = Rb
    sol, info = dgbtrs(fac.lu, lay.kl, lay.ku, R, fac.piv)
    if info != 0:
        return None

    X = np.zeros((n, k))
    X[lay.variables] = sol[lay.var_pos]
    Zs = X + Z  # the plan z = y + z_ref
    AX = _matmul(A, Zs)
    Y = np.zeros((m, k))
    Y[lay.rows] = sol[lay.row_pos]
    lam_all = fac.multipliers(sol) if br.size else np.zeros((0, k))
    Y[br] = lam_all
    Y[r_slack:, 0] = -q[isg:]

    # Check rows, each "<= 0": every inequality row within its finite bounds and the active
    # bounds' multipliers of the optimal sign. The slacks' own bounds cannot fail (they are
    # fixed at zero) and are left out. The equality rows hold by construction; their
    # residual is bounded by eq_residual |theta|_1 instead (checked per step).
    is_eq = np.zeros(m, dtype=bool)
    is_eq[eq] = True
    is_eq[r_slack:] = True
    eq_residual = float(np.max(np.abs(AX[eq] - LB[eq])))
    checks: list[FloatArray] = []
    ineq = np.flatnonzero(~is_eq)
    lo_rows = ineq[np.isfinite(lb[ineq])]
    c = -AX[lo_rows]
    c[:, 0] += lb[lo_rows] - ROW_TOL
    checks.append(c)
    hi_rows = ineq[np.isfinite(ub[ineq])]
    c = AX[hi_rows].copy()
    c[:, 0] -= ub[hi_rows] + ROW_TOL
    checks.append(c)
    if br.size:
        lam = lam_all
        c = np.concatenate([lam[lower], -lam[upper]])
        c[:, 0] -= DUAL_TOL
        checks.append(c)
    C = np.concatenate(checks)

    # Predicted leader speed and acceleration at the stage ends.
    VL = np.zeros((N + 1, k))
    VL[:, 4], VL[:, 5] = vv, va
    AL = np.zeros((N + 1, k))
    AL[:, 4], AL[:, 5] = av, aa
    W = np.concatenate([C, Zs[:iu + N], VL, AL])
    if not (math.isfinite(float(W.sum())) and math.isfinite(float(Y.sum())) and math.isfinite(eq_residual)):
        return None  # NaN and inf propagate to the sums
    return ParametricMap(key=key, Px=Px, active=(lower.copy(), upper.copy()), Wt=np.ascontiguousarray(W.T),
                         Yt=np.ascontiguousarray(Y.T), n_check=C.shape[0], eq_residual=eq_residual, n=n, N=N)
