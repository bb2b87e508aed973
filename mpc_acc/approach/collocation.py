"""The minimum-jerk approach as a CasADi direct-collocation optimal control problem.

Transcription
-------------
``[0, tf]`` is cut into ``N`` intervals of length ``h``. On each interval the
control (jerk) is a polynomial of degree ``degree - 1`` interpolating its values
at the ``degree`` Legendre or Radau collocation points (``control="polynomial"``),
or a constant (``control="constant"``). The states are the polynomials of degree
``degree``, ``degree + 1`` and ``degree + 2`` that integrate it exactly, so the
collocation conditions hold identically and continuity is imposed at the
interval ends. The cost ``int jerk^2 dt`` is the collocation quadrature, which is
exact for the squared control (Legendre quadrature with ``d`` points is exact to
degree ``2d - 1``, Radau to ``2d - 2``; the square has degree ``2d - 2``).

Consequence: the discrete problem is the continuous one restricted to
piecewise-polynomial jerk. When no limit binds and ``degree >= 3`` the optimal
jerk (a quadratic) lies in that space, so the discrete optimum *is* the quintic
of Eq. 14, up to solver tolerance, for any ``N``. Piecewise-constant control
converges to it as ``N`` grows (see :mod:`mpc_acc.approach.verify`).

Path constraints
----------------
Limits are imposed on the Bernstein coefficients of each interval's polynomials
(acceleration, jerk, speed, and ``gap - time_gap * v``). A polynomial lies in
the convex hull of its Bernstein coefficients, so the limits then hold at every
instant, not only at the collocation points; the price is a slightly
conservative solution when a limit binds. A speed-dependent jerk limit (ISO
15622:2018) is imposed with an upper bound ``vbar`` of the speed on each
interval: the limit does not grow with speed, so ``jerk_limit(vbar)`` is safe.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from math import comb
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt
from numpy.polynomial import polynomial as npoly

from mpc_acc.approach.problem import Approach
from mpc_acc.approach.trajectory import Trajectory
from mpc_acc.errors import InputError
from mpc_acc.limits import LimitProfile

__all__ = [
    "CONTROLS",
    "SCHEMES",
    "CollocationOCP",
    "CollocationResult",
    "CollocationSettings",
    "get_ocp",
    "solve_collocation",
]

FloatArray = npt.NDArray[np.float64]

SCHEMES = ("legendre", "radau")
CONTROLS = ("polynomial", "constant")
CONSTRAINT_KINDS = ("accel_max", "accel_min", "jerk", "speed_min", "time_gap")


@dataclass(frozen=True)
class CollocationSettings:
    """Shape of the transcription (one solver is built per distinct settings).

    Attributes
    ----------
    intervals : int
        Number of intervals N (1..2000).
    degree : int
        Number of collocation points per interval (1..9).
    scheme : {"legendre", "radau"}
        Collocation points.
    control : {"polynomial", "constant"}
        Jerk parameterisation within an interval.
    free_tf : bool
        Minimise ``J + weight * tf`` over ``tf`` as well.
    tol : float
        IPOPT convergence tolerance.
    """

    intervals: int = 40
    degree: int = 3
    scheme: str = "legendre"
    control: str = "polynomial"
    free_tf: bool = False
    tol: float = 1e-12

    def __post_init__(self) -> None:
        if not _is_int(self.intervals) or not 1 <= self.intervals <= 2000:
            raise InputError(f"collocation intervals = {self.intervals!r} out of range (allowed: integer in [1, 2000])")
        if not _is_int(self.degree) or not 1 <= self.degree <= 9:
            raise InputError(f"collocation degree = {self.degree!r} out of range (allowed: integer in [1, 9])")
        if self.scheme not in SCHEMES:
            raise InputError(f"collocation scheme = {self.scheme!r} unknown (allowed: {', '.join(SCHEMES)})")
        if self.control not in CONTROLS:
            raise InputError(f"collocation control = {self.control!r} unknown (allowed: {', '.join(CONTROLS)})")
        if not (math.isfinite(self.tol) and 0.0 < self.tol < 1e-2):
            raise InputError(f"collocation tol = {self.tol!r} out of range (allowed: (0, 0.01))")


@dataclass(frozen=True)
class CollocationResult:
    """The solution of one collocation OCP.

    Attributes
    ----------
    t : ndarray
        Node times [s]: every interval start, every collocation point, and tf.
    trajectory : Trajectory
        Follower and leader at the node times.
    tf : float
        Reaching time [s] (optimised when ``free_tf``).
    cost : float
        ``int jerk^2 dt`` of the discrete solution (exact quadrature).
    objective : float
        What was minimised (``cost`` plus ``weight * tf`` when ``free_tf``).
    status : str
        IPOPT's return status.
    success : bool
        Whether IPOPT reports success.
    iterations : int
        IPOPT iterations.
    solve_time_s : float
        Wall time of the solve call [s].
    active : dict
        For each constraint kind, the number of intervals on which it is active
        (its tightest Bernstein coefficient within ``1e-6`` of the bound).
    settings : CollocationSettings
        The transcription.
    """

    t: FloatArray
    trajectory: Trajectory
    tf: float
    cost: float
    objective: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    active: dict[str, int]
    settings: CollocationSettings
    _poly: FloatArray = field(repr=False)
    _leader: tuple[float, float, float] = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """The result as plain JSON-ready values (times [s], cost [m^2/s^5], IPOPT status, settings, summary)."""
        return {"method": "collocation", "tf": float(self.tf), "cost": float(self.cost),
                "objective": float(self.objective), "status": self.status, "success": bool(self.success),
                "iterations": int(self.iterations), "solve_time_s": float(self.solve_time_s),
                "active_intervals": dict(self.active), "active_constraints": self.active_constraints,
                "settings": dataclasses.asdict(self.settings), "summary": self.trajectory.summary()}

    @property
    def active_constraints(self) -> list[str]:
        """Names of the constraint kinds that are active anywhere."""
        return [k for k, n in self.active.items() if n > 0]

    def dense(self, t: npt.ArrayLike) -> Trajectory:
        """Evaluate the piecewise-polynomial solution exactly at times ``t`` in [0, tf]."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.tf)
        n = self.settings.intervals
        h = self.tf / n
        k = np.minimum((tt / h).astype(int), n - 1)
        tau = tt / h - k
        coeffs = self._poly[k]  # (m, 4, deg+1): monomials in tau of x, v, a, jerk
        vals = np.zeros((tt.size, 4))
        for q in range(4):
            vals[:, q] = np.array([npoly.polyval(tau[i], coeffs[i, q]) for i in range(tt.size)])
        s0, vl0, al0 = self._leader
        return Trajectory(
            tt, vals[:, 0], vals[:, 1], vals[:, 2], vals[:, 3],
            s0 + vl0 * tt + 0.5 * al0 * tt * tt, vl0 + al0 * tt, np.full_like(tt, al0),
        )


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _bernstein_matrix(n: int) -> FloatArray:
    """Map monomial coefficients (degree n, on [0, 1]) to Bernstein coefficients."""
    m = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for j in range(i + 1):
            m[i, j] = comb(i, j) / comb(n, j)
    return m


def _lagrange_monomials(nodes: FloatArray) -> FloatArray:
    """Row i: monomial coefficients (ascending) of the i-th Lagrange basis polynomial."""
    d = len(nodes)
    out = np.zeros((d, d))
    for i in range(d):
        c = np.array([1.0])
        for j in range(d):
            if j != i:
                c = npoly.polymul(c, np.array([-nodes[j], 1.0]) / (nodes[i] - nodes[j]))
        out[i, : len(c)] = c
    return out


class CollocationOCP:
    """A collocation OCP of a fixed shape, built once and solved many times.

    Parameters
    ----------
    settings : CollocationSettings
        The transcription.
    limits : LimitProfile
        Path constraints (their numbers are baked into the solver).

    Notes
    -----
    Problem data (initial state, leader, driver, ``tf`` or the time weight) are
    NLP parameters, so solving a new approach of the same shape reuses the
    compiled solver.
    """

    def __init__(self, settings: CollocationSettings, limits: LimitProfile) -> None:
        self.settings = settings
        self.limits = limits
        self._build()

    # -- construction -------------------------------------------------------
    def _build(self) -> None:
        s = self.settings
        lim = self.limits
        n, d = s.intervals, s.degree
        nodes = np.asarray(ca.collocation_points(d, s.scheme), dtype=float)
        lag = _lagrange_monomials(nodes)
        weights = np.array([npoly.polyval(1.0, npoly.polyint(lag[i])) for i in range(d)])
        nu = d if s.control == "polynomial" else 1
        # Monomial coefficients of the jerk in tau from the control values.
        u_map = lag.T if s.control == "polynomial" else np.ones((1, 1))  # (ncoef, nu)
        ncu = u_map.shape[0]
        deg_x = ncu + 2  # degree of x in tau

        # Parameters: v0, a0, gap0, vl0, al0, P, tau_d, 1/(2d) - 1/(2d_l), tf or weight
        par = ca.SX.sym("par", 9)
        v0, a0, gap0, vl0, al0, P, tau_d, dk, tpar = (par[i] for i in range(9))
        X = ca.SX.sym("X", 3, n + 1)
        U = ca.SX.sym("U", nu, n)
        vbar = ca.SX.sym("vbar", n) if not lim.jerk_is_constant else ca.SX.sym("vbar", 0)
        tfv = ca.SX.sym("tf") if s.free_tf else tpar
        h = tfv / n

        g: list[Any] = []
        lbg: list[float] = []
        ubg: list[float] = []
        kinds: list[tuple[str, int]] = []  # for inequality rows: (kind, interval)

        def add(expr: Any, lo: float, hi: float, kind: str = "", k: int = -1) -> None:
            size = expr.shape[0]
            g.append(expr)
            lbg.extend([lo] * size)
            ubg.extend([hi] * size)
            kinds.extend([(kind, k)] * size)

        add(X[:, 0] - ca.vertcat(0.0, v0, a0), 0.0, 0.0)
        bern = {q: _bernstein_matrix(q) for q in range(deg_x + 2)}
        cost: Any = 0
        polys = []
        for k in range(n):
            xk, vk, ak = X[0, k], X[1, k], X[2, k]
            m = ca.mtimes(ca.DM(u_map), U[:, k])  # jerk monomials, length ncu
            # Exact integrals in tau (d/dt = (1/h) d/dtau).
            ca_ = ca.vertcat(ak, *[h * m[i] / (i + 1) for i in range(ncu)])
            cv = ca.vertcat(vk, *[h * ca_[i] / (i + 1) for i in range(ncu + 1)])
            cx = ca.vertcat(xk, *[h * cv[i] / (i + 1) for i in range(ncu + 2)])
            # End of interval: continuity.
            end = ca.vertcat(ca.sum1(cx), ca.sum1(cv), ca.sum1(ca_))
            add(X[:, k + 1] - end, 0.0, 0.0)
            if s.control == "polynomial":
                cost = cost + h * ca.dot(ca.DM(weights), U[:, k] ** 2)
            else:
                cost = cost + h * U[0, k] ** 2
            polys.append(ca.vertcat(*[_pad(c, deg_x + 1) for c in (cx, cv, ca_, m)]))
            if not lim.bounded:
                continue
            ba = ca.mtimes(ca.DM(bern[ncu]), ca_)
            if math.isfinite(lim.a_max) or math.isfinite(lim.a_min):
                add(ba, lim.a_min, lim.a_max, "accel", k)
            bv = ca.mtimes(ca.DM(bern[ncu + 1]), cv)
            add(bv, 0.0, math.inf, "speed_min", k)
            bu = ca.mtimes(ca.DM(bern[ncu - 1]), m)
            if lim.jerk_is_constant:
                if math.isfinite(lim.jerk_max):
                    add(bu, -lim.jerk_max, lim.jerk_max, "jerk", k)
            else:
                add(vbar[k] - bv, 0.0, math.inf)
                jl = lim.jerk_limit_expr(vbar[k])
                add(jl - bu, 0.0, math.inf, "jerk_hi", k)
                add(jl + bu, 0.0, math.inf, "jerk_lo", k)
            if lim.time_gap > 0.0:
                t0 = k * h
                # Leader position in tau: S0 + vl0 (t0 + h tau) + al0/2 (t0 + h tau)^2.
                cl = ca.vertcat(
                    gap0 + vl0 * t0 + 0.5 * al0 * t0 * t0,
                    (vl0 + al0 * t0) * h,
                    0.5 * al0 * h * h,
                )
                gq = _pad(cl, deg_x + 1) - cx - lim.time_gap * _pad(cv, deg_x + 1)
                add(ca.mtimes(ca.DM(bern[deg_x]), gq), 0.0, math.inf, "time_gap", k)

        # Terminal target (Eq. 13 with Eq. 12's speed terms).
        vT = vl0 + al0 * tfv
        xT = gap0 + vl0 * tfv + 0.5 * al0 * tfv * tfv - (P + tau_d * vT + vT * vT * dk)
        add(X[:, n] - ca.vertcat(xT, vT, al0), 0.0, 0.0)

        wvars = [ca.vec(X), ca.vec(U), vbar]
        objective: Any = cost
        if s.free_tf:
            wvars.append(tfv)
            objective = cost + tpar * tfv
        w = ca.vertcat(*wvars)
        nlp = {"x": w, "p": par, "f": objective, "g": ca.vertcat(*g)}
        linear = lim.jerk_is_constant and not s.free_tf
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": s.tol,
                "acceptable_tol": max(s.tol, 1e-8),
                "max_iter": 500,
                # Constraints are met exactly, not within IPOPT's default relaxation of 1e-8.
                "bound_relax_factor": 0.0,
                "hessian_constant": "yes" if linear else "no",
                "jac_c_constant": "yes" if linear else "no",
                "jac_d_constant": "yes" if linear else "no",
            },
        }
        self._solver = ca.nlpsol("minjerk_collocation", "ipopt", nlp, opts)
        self._lbg = np.array(lbg)
        self._ubg = np.array(ubg)
        self._kinds = kinds
        self._nx, self._nu, self._nvbar = 3 * (n + 1), nu * n, vbar.shape[0]
        self._fun = ca.Function("post", [w, par], [ca.horzcat(*polys).T, cost])
        self._tau_nodes = nodes
        self._deg_x = deg_x

    # -- solving --------------------------------------------------------------
    def solve(
        self, approach: Approach, weight: float | None = None, tf_guess: float | None = None
    ) -> CollocationResult:
        """Solve the OCP for ``approach``.

        Parameters
        ----------
        approach : Approach
            The problem data (its limit profile must be this OCP's).
        weight : float, optional
            Time weight ``w`` of ``J + w tf``; required when ``free_tf``.
        tf_guess : float, optional
            Initial guess of ``tf`` for ``free_tf`` (default: ``approach.tf``).
        """
        s = self.settings
        if approach.limits.name != self.limits.name:
            raise InputError(f"OCP built for limits {self.limits.name!r}, approach has {approach.limits.name!r}")
        if s.free_tf:
            if weight is None or not (math.isfinite(weight) and weight > 0.0):
                raise InputError(f"free-final-time weight = {weight!r} out of range (allowed: > 0)")
            tpar = weight
            tf0 = approach.tf if tf_guess is None else tf_guess
        else:
            tpar = approach.tf
            tf0 = approach.tf
        dk = 0.5 / approach.d - 0.5 / approach.d_l
        par = np.array([approach.v_f0, approach.a_f0, approach.gap0, approach.v_l0, approach.a_l0,
                        approach.P, approach.tau_d, dk, tpar])
        w0 = self._initial_guess(approach, tf0)
        lbx = -np.inf * np.ones_like(w0)
        ubx = np.inf * np.ones_like(w0)
        if s.free_tf:
            lbx[-1], ubx[-1] = 1e-2, 3600.0
        t0 = time.perf_counter()
        sol = self._solver(x0=w0, p=par, lbg=self._lbg, ubg=self._ubg, lbx=lbx, ubx=ubx)
        elapsed = time.perf_counter() - t0
        stats = self._solver.stats()
        wopt = np.asarray(sol["x"]).ravel()
        tf = float(wopt[-1]) if s.free_tf else approach.tf
        poly_dm, cost_dm = self._fun(wopt, par)
        poly = np.asarray(poly_dm).reshape(s.intervals, 4, self._deg_x + 1)
        gval = np.asarray(sol["g"]).ravel()
        active = self._active(gval)
        tnodes = self._node_times(tf)
        res = CollocationResult(
            t=tnodes, trajectory=None,  # type: ignore[arg-type]
            tf=tf, cost=float(cost_dm), objective=float(sol["f"]),
            status=str(stats.get("return_status", "unknown")), success=bool(stats.get("success", False)),
            iterations=int(stats.get("iter_count", -1)), solve_time_s=elapsed, active=active,
            settings=s, _poly=poly, _leader=(approach.gap0, approach.v_l0, approach.a_l0),
        )
        object.__setattr__(res, "trajectory", res.dense(tnodes))
        return res

    def _node_times(self, tf: float) -> FloatArray:
        n = self.settings.intervals
        h = tf / n
        pts = np.concatenate([[0.0], self._tau_nodes])
        t = (np.arange(n)[:, None] + pts[None, :]) * h
        return np.unique(np.concatenate([t.ravel(), [tf]]))

    def _initial_guess(self, approach: Approach, tf: float) -> FloatArray:
        # Coasting at constant speed: feasible for the dynamics, not the target.
        n = self.settings.intervals
        t = np.linspace(0.0, tf, n + 1)
        X = np.vstack([approach.v_f0 * t, np.full_like(t, approach.v_f0), np.zeros_like(t)])
        parts = [X.T.ravel(), np.zeros(self._nu), np.full(self._nvbar, max(approach.v_f0, approach.v_l0))]
        if self.settings.free_tf:
            parts.append(np.array([tf]))
        return np.concatenate(parts)

    def _active(self, gval: FloatArray, tol: float = 1e-6) -> dict[str, int]:
        hit: dict[str, set[int]] = {k: set() for k in CONSTRAINT_KINDS}
        for i, (kind, k) in enumerate(self._kinds):
            if not kind:
                continue
            lo, hi = self._lbg[i], self._ubg[i]
            near_lo = math.isfinite(lo) and gval[i] - lo <= tol * max(1.0, abs(lo))
            near_hi = math.isfinite(hi) and hi - gval[i] <= tol * max(1.0, abs(hi))
            if kind == "accel":
                if near_hi:
                    hit["accel_max"].add(k)
                if near_lo:
                    hit["accel_min"].add(k)
            elif kind in ("jerk", "jerk_hi", "jerk_lo"):
                if near_lo or near_hi:
                    hit["jerk"].add(k)
            elif near_lo or near_hi:
                hit[kind].add(k)
        return {k: len(v) for k, v in hit.items()}


def _pad(c: Any, length: int) -> Any:
    """Pad a column of monomial coefficients with zeros to ``length``."""
    extra = length - c.shape[0]
    return ca.vertcat(c, ca.SX.zeros(extra)) if extra > 0 else c


_CACHE: dict[tuple[CollocationSettings, str], CollocationOCP] = {}


def get_ocp(settings: CollocationSettings, limits: LimitProfile) -> CollocationOCP:
    """The OCP of this shape, built on first use and cached."""
    key = (settings, limits.name)
    ocp = _CACHE.get(key)
    if ocp is None or ocp.limits != limits:
        ocp = CollocationOCP(settings, limits)
        _CACHE[key] = ocp
    return ocp


def solve_collocation(
    approach: Approach,
    settings: CollocationSettings | None = None,
    weight: float | None = None,
) -> CollocationResult:
    """Solve ``approach`` by direct collocation (a cached solver per shape).

    Parameters
    ----------
    approach : Approach
        The problem.
    settings : CollocationSettings, optional
        The transcription; defaults to ``CollocationSettings()``.
    weight : float, optional
        Time weight for ``settings.free_tf``.
    """
    s = settings or CollocationSettings()
    return get_ocp(s, approach.limits).solve(approach, weight=weight)
