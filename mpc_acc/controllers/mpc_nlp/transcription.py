r"""mpc-nlp's NLP, transcribed once into CasADi and compiled into two IPOPT instances.

The follower's position ``x``, speed and acceleration are states at the stage
ends; ``gap_k = x_{l,k} - x_k`` with the predicted leader position
``x_{l,k}`` (a parameter). Two equivalent transcriptions
(option ``transcription``):

``"exact"`` (default)
    The stage map of the triple integrator under constant jerk,
    ``x+ = x + v h + a h^2/2 + u h^3/6``, ``v+ = v + a h + u h^2/2``,
    ``a+ = a + u h``, as equality constraints (multiple shooting).
``"radau"``
    Direct collocation: each state is a degree-3 polynomial on the stage
    through the stage start and the three Radau points (the last one is the
    stage end), and ``(x, v, a)' = (v, a, u)`` is imposed at the Radau points.

They have the same solution. With ``u`` constant on a stage the collocation
equation for ``a`` makes the quadratic ``a'`` equal to ``u`` at three points,
so ``a' = u`` identically and ``a`` is the exact (linear) solution; then
``v'`` (quadratic) equals the exact linear ``a`` at three points, so ``v`` is
exact, and likewise ``x``. Eliminating the six interior collocation values of
a stage therefore leaves exactly the stage map above, which is why "exact" is
the default: the same NLP with a third of the variables (measured faster).

The cost is

.. math::

    w_u \sum_k u_k^2 h_k + \sum_{k \ge 1} w_{s,k} (gap_k - S(v_k, v_{l,k}))^2
    + w_{v,k} (v_k - r_{v,k})^2 + w_{a,k} (a_k - r_{a,k})^2 + \text{slack penalties}

with the exact headway ``S(v, v_l) = P + tau_d v + v^2 / (2 d) - v_l^2 / (2 d_l)``
(quadratic in ``v_k``: a genuine NLP). The stage lengths, the leader
prediction, the per-stage weights and targets, ``v_set`` and the
follow/cruise switch are parameters (layout :attr:`NlpTranscription.slices`),
set each step by :mod:`~mpc_acc.controllers.mpc_nlp.stepdata`. The time gap
``gap >= (time_gap + margin) v`` and, when following, ``v <= v_set`` are soft
(slacks with large penalties); a speed-dependent jerk limit is a constraint,
a constant one a bound.

This is the only module of the package that imports CasADi.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from mpc_acc.approach.headway import Headway
from mpc_acc.controllers.base import ControllerConfig
from mpc_acc.controllers.mpc_nlp.options import MpcNlpOptions

__all__ = ["NlpTranscription"]

FloatArray = npt.NDArray[np.float64]

# IPOPT settings of both instances (the option ``ipopt`` is applied over them).
_IPOPT_BASE: dict[str, Any] = {
    "print_level": 0,
    "sb": "yes",
    # The ACC limits are hard: do not let IPOPT relax the bounds.
    "bound_relax_factor": 0.0,
    # No automatic scaling: IPOPT's gradient-based scaling divides the objective by
    # up to ~1e5 here (large terminal weights), and tol then means a 1e-3 m plan
    # error on the paper's approach instead of 1e-5 m (measured).
    "nlp_scaling_method": "none",
    "mu_strategy": "adaptive",
}

# What the warm-started instance adds: start close to the previous solution's barrier path.
_IPOPT_WARM: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "mu_init": 1e-4,
}


def _param_sizes(n: int) -> dict[str, int]:
    """Parameter vector blocks, in order."""
    return {
        "init": 2,  # v0, a0 (the follower's position is 0 at the plan start)
        "hs": n,  # stage lengths
        "xl": n + 1,  # leader position
        "vl": n + 1,  # leader speed
        "rv": n,  # speed target, stages 1..N
        "ra": n,  # acceleration target, stages 1..N
        "ws": n,  # weight of (gap - S)^2
        "wv": n,  # weight of the speed error
        "wa": n,  # weight of the acceleration error
        "follow": 1,  # 1 following, 0 cruising
        "vset": 1,
    }


def _lagrange_derivatives(nodes: FloatArray) -> FloatArray:
    """``D[j, i] = l_i'(nodes[j])`` for the Lagrange basis on ``nodes``."""
    m = len(nodes)
    D = np.zeros((m, m))
    for i in range(m):
        others = [nodes[q] for q in range(m) if q != i]
        coef = np.poly(others) / np.prod([nodes[i] - o for o in others])
        D[:, i] = np.polyval(np.polyder(coef), nodes)
    return D


class NlpTranscription:
    """The NLP built once: its layout, constant constraint bounds and the IPOPT instances.

    Decision vector ``w = (vec(X), U, Sg, Sv, Z)``: the states ``X`` (3 x
    (N+1), stage by stage ``x, v, a``), the jerks ``U`` (N), the time-gap and
    ``v_set`` slacks (N each) and, for ``"radau"``, the six interior
    collocation values of each stage ``Z`` (6 N).

    Parameters
    ----------
    config : ControllerConfig
        Horizon, limits and the Eq. 12 parameters.
    options : MpcNlpOptions
        The transcription, the structural weights (``w_u``, slack penalties),
        the time-gap margin and the IPOPT settings.

    Attributes
    ----------
    transcription : str
        ``"exact"`` or ``"radau"``.
    n : int
        Number of stages N.
    nx : int
        Number of state values ``3 (N + 1)`` (the head of ``w``).
    nw : int
        Length of the decision vector.
    n_par : int
        Length of the parameter vector.
    slices : dict of str to slice
        Where each parameter block lies in the parameter vector.
    lbg, ubg : ndarray
        Constraint bounds (the same every step).
    jerk_is_bound : bool
        Whether the jerk limit is constant, and so a bound on ``U`` rather than a constraint.
    radau_tau : ndarray
        The two interior Radau points on ``[0, 1]`` (for the initial guess of ``Z``).
    solver_cold, solver_warm : casadi.Function
        IPOPT from a primal guess only, and warm-started with the multipliers
        (public so that tests can put a failing solver in their place).
    """

    def __init__(self, config: ControllerConfig, options: MpcNlpOptions) -> None:
        lim = config.limits
        n = config.horizon
        o = options
        self.transcription = o.transcription
        self.n = n
        self.nx = 3 * (n + 1)

        self.slices: dict[str, slice] = {}
        off = 0
        for key, size in _param_sizes(n).items():
            self.slices[key] = slice(off, off + size)
            off += size
        self.n_par = off
        par = ca.SX.sym("par", off)

        def pp(key: str) -> Any:
            return par[self.slices[key]]

        v0, a0 = pp("init")[0], pp("init")[1]
        hs = pp("hs")
        xl, vl = pp("xl"), pp("vl")
        rv, ra = pp("rv"), pp("ra")
        ws, wv, wa = pp("ws"), pp("wv"), pp("wa")
        follow, vset = pp("follow")[0], pp("vset")[0]

        X = ca.SX.sym("X", 3, n + 1)  # rows: x, v, a
        U = ca.SX.sym("U", n)
        Sg = ca.SX.sym("Sg", n)  # time-gap slack, stages 1..N
        Sv = ca.SX.sym("Sv", n)  # v <= v_set slack, stages 1..N
        Z = ca.SX.sym("Z", 6 * n if o.transcription == "radau" else 0)

        g: list[Any] = []
        lbg: list[float] = []
        ubg: list[float] = []

        def add(expr: Any, lo: float, hi: float) -> None:
            g.append(expr)
            lbg.extend([lo] * expr.shape[0])
            ubg.extend([hi] * expr.shape[0])

        add(X[:, 0] - ca.vertcat(0.0, v0, a0), 0.0, 0.0)
        tau = np.concatenate([[0.0], np.asarray(ca.collocation_points(3, "radau"), dtype=float)])
        self.radau_tau = tau[1:3].copy()
        if o.transcription == "exact":
            for k in range(n):
                xk, vk, ak, uk, h = X[0, k], X[1, k], X[2, k], U[k], hs[k]
                nxt = ca.vertcat(
                    xk + vk * h + ak * h**2 / 2 + uk * h**3 / 6,
                    vk + ak * h + uk * h**2 / 2,
                    ak + uk * h,
                )
                add(X[:, k + 1] - nxt, 0.0, 0.0)
        else:
            D = _lagrange_derivatives(tau)  # D[j, i] = l_i'(tau_j)
            Zm = ca.reshape(Z, 6, n)
            for k in range(n):
                Y = [X[:, k], Zm[0:3, k], Zm[3:6, k], X[:, k + 1]]
                for j in range(1, 4):
                    dy = sum((float(D[j, i]) * Y[i] for i in range(4)), ca.SX.zeros(3))
                    f = ca.vertcat(Y[j][1], Y[j][2], U[k])
                    add(dy - hs[k] * f, 0.0, 0.0)

        gap = xl - X[0, :].T
        vv = X[1, :].T
        aa = X[2, :].T
        headway = Headway.from_config(config).polynomial(vv, vl)  # exact Eq. 12, quadratic in v
        e_s = (gap - headway)[1:]
        e_v = vv[1:] - rv
        e_a = aa[1:] - ra
        cost = o.w_u * ca.dot(hs, U**2)  # CasADi drops the factor 1.0: the default graph is w_u-free
        cost += ca.dot(ws, e_s**2) + ca.dot(wv, e_v**2) + ca.dot(wa, e_a**2)
        cost += o.slack_lin * ca.sum1(Sg) + o.slack_quad * ca.sumsqr(Sg)
        cost += o.vset_slack_lin * ca.sum1(Sv) + o.vset_slack_quad * ca.sumsqr(Sv)

        # Soft time gap and soft v <= v_set, only when following (follow = 1).
        # The margin keeps the realised time gap above the limit although the constraint is
        # soft and imposed at the stage ends only; no margin where the profile has no time gap.
        tg = lim.time_gap + (o.time_gap_margin if lim.time_gap > 0.0 else 0.0)
        add(follow * (gap[1:] - tg * vv[1:]) + Sg, 0.0, math.inf)
        add(follow * (vv[1:] - vset) - Sv, -math.inf, 0.0)
        self.jerk_is_bound = lim.jerk_is_constant
        if not lim.jerk_is_constant:
            jl = ca.vertcat(*[lim.jerk_limit_expr(vv[k]) for k in range(n)])
            add(jl - U, 0.0, math.inf)
            add(jl + U, 0.0, math.inf)

        w = ca.vertcat(ca.vec(X), U, Sg, Sv, Z)
        self.nw = int(w.shape[0])
        self.lbg = np.array(lbg)
        self.ubg = np.array(ubg)
        nlp = {"x": w, "p": par, "f": cost, "g": ca.vertcat(*g)}
        # The step's time budget: half of it for the warm call, half for a cold retry. CPU time, not
        # wall time: on a loaded machine a wall-clock limit cut solves short at random (a cold
        # 31-iteration solve took 52 ms of wall time while other jobs ran).
        wall = {"max_cpu_time": 0.5 * o.step_budget * config.dt} if o.step_budget > 0.0 else {}
        base = {**_IPOPT_BASE, "tol": o.tol, "max_iter": o.max_iter, **wall, **o.ipopt_options}
        warm = {**base, **_IPOPT_WARM}
        self.solver_cold: Any = ca.nlpsol("mpc_nlp_cold", "ipopt", nlp, {"print_time": False, "ipopt": base})
        self.solver_warm: Any = ca.nlpsol("mpc_nlp_warm", "ipopt", nlp, {"print_time": False, "ipopt": warm})
        self._headway = ca.Function("mpc_nlp_headway", [w, par], [headway])

    def headway(self, w: FloatArray, par: FloatArray) -> FloatArray:
        """The exact Eq. 12 headway ``S(v_k, v_l,k)`` at the stage ends of a solution ``w`` [m]."""
        return np.asarray(self._headway(w, par), dtype=float).ravel()
