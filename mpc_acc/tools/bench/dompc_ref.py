r"""Reference implementation of mpc-qp's regulation problem in do-mpc (benchmark only).

:class:`DoMpcController` solves, with do-mpc and IPOPT, the optimal control
problem that :class:`~mpc_acc.controllers.mpc_qp.controller.MpcQpController` solves in its
*regulation mode* (no time-scaled approach engaged: ``T_rem = 0``, so the
horizon is ``N`` uniform stages of ``h = dt``). It exists to time mpc-qp
against a general-purpose NMPC toolbox on the same problem and to cross-check
its closed-loop behaviour; it is not in the controller registry (do-mpc is an
optional dependency) and :mod:`mpc_acc.tools.bench.cases` constructs it directly.

Model
-----
A do-mpc *discrete* model with states ``(gap, v, a)``, inputs ``(u, s_tg,
s_v)`` (jerk and the two slacks of stage ``k``, see below) and the exact
zero-order-hold triple-integrator step over ``h = dt``::

    gap+ = gap + dx_l - (v h + a h^2/2 + u h^3/6),  v+ = v + a h + u h^2/2,  a+ = a + u h

The time-varying parameters of stage ``k`` carry the leader prediction (its
displacement ``dx_l`` over the stage, ``v_l`` and ``a_l`` at the stage end,
from :func:`~mpc_acc.controllers.common.prediction.leader_prediction` with mpc-qp's
``leader_accel_time``), the tracking weights, the acceleration and jerk
bounds and ``v_set``. The stage lengths and stage-end times are the mirrored
controller's own floating-point grid
(:func:`~mpc_acc.controllers.common.horizon.stage_lengths` over ``N dt`` and
:func:`~mpc_acc.controllers.common.horizon.stage_times`; mpc-nlp sets the last
time to ``N dt`` exactly, mpc-qp does not), because the prediction is
discontinuous where a braking leader stops and that stop falls on a stage
end every step of its last ``N dt`` of braking at 10 Hz: with times 1e-16 s
apart the stage tracks ``a_l = 0`` instead of the braking ``a_l`` (measured:
1.2 m/s^3 in the first jerk at stop_and_go's t = 14 s, N = 10).

Every term of mpc-qp's QP is attached to the *stage-end* state ``x_{k+1}``;
do-mpc evaluates ``lterm`` and ``set_nl_cons`` at ``(x_k, u_k, tvp_k)``, so
both are written in terms of the model's next-state expression
``x_{k+1} = f(x_k, u_k, tvp_k)``. The terminal weights are part of the
weights of the last stage (``mterm = 0``).

Cost (per stage, ``k = 0..N-1``)::

    w_u u_k^2 h + w_gap h e_g^2 + w_v h (v_{k+1} - v_l)^2 + w_a h (a_{k+1} - a_l)^2
    + slack_lin (s_tg + s_v) + slack_quad (s_tg^2 + s_v^2)

plus at the last stage ``terminal_gain_reg`` times the minimum-jerk stiffness
``720/T^5, 192/T^3, 9/T`` (``T = N dt``,
:func:`~mpc_acc.controllers.common.horizon.terminal_stiffness`) on the same
three errors. The gap error ``e_g`` is ``gap - S`` with, by default
(``headway = "tangent"``), mpc-qp's linearisation of Eq. 12: the tangent at
``v = v_l`` through mpc-qp's target gap
(:meth:`~mpc_acc.approach.headway.Headway.equilibrium`) with the slope
``tau_d + v_q / d`` of the leader speed rounded to ``slope_speed_step``, so
the problem is *the same QP*; ``headway = "exact"`` keeps
``S(v, v_l) = P + tau_d v + v^2/(2d) - v_l^2/(2 d_l)``
(:func:`~mpc_acc.approach.headway.target_headway`, the NLP of mpc-nlp).
In free cruise (no leader in range) the gap is untracked and ``v`` tracks
``v_set`` with ``w_cruise_v``/``w_cruise_a``.

Constraints: hard ``a_lo,k <= a_{k+1} <= a_hi,k`` (mpc-qp's bounds, relaxed to
what the jerk limit can reach when ``a_0`` is outside), ``v_{k+1} >= 0``,
``|u_k| <=`` jerk limit (input bounds for a constant limit, else a stage
parameter evaluated at the previous plan's speeds as in mpc-qp); soft
``gap_{k+1} - (time_gap + time_gap_margin) v_{k+1} >= -s_tg`` (following only)
and ``v_{k+1} <= v_set + s_v``. The slacks are inputs with lower bound 0
rather than do-mpc's ``soft_constraint=True``, because do-mpc's slack
penalty is linear only and mpc-qp's has a quadratic part too.

The command is the first planned jerk clipped exactly like mpc-qp's. When
IPOPT fails the previous plan is continued (while it is less than ``N`` steps
old), else mpc-qp's bounded braking law is used. There is no sensor-fault
handling: a leader that is not finite and in range means free cruise.

Options (``config.options``)
----------------------------
``w_u``, ``w_gap``, ``w_v``, ``w_a``, ``terminal_gain_reg``, ``w_cruise_v``,
``w_cruise_a``, ``slack_lin``, ``slack_quad``, ``time_gap_margin``,
``slope_speed_step``, ``leader_accel_time`` (defaults: mpc-qp's), ``headway``
(``"tangent"`` or ``"exact"``), ``grid`` (``"mpc-qp"`` or ``"mpc-nlp"``, whose
stage-end times to use; default: mpc-nlp's with the exact headway, else
mpc-qp's), ``tol`` (IPOPT tolerance, 1e-8),
``max_iter`` (IPOPT, 500), ``ipopt`` (a dict of further IPOPT options).
``shield`` and the driver-model sections (``gm``, ``helly``, ``idm``) are
ignored.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.approach.headway import Headway, target_headway
from mpc_acc.controllers.base import Command, Controller, ControllerConfig, Observation
from mpc_acc.controllers.common.commands import braking_jerk, clip_jerk
from mpc_acc.controllers.common.horizon import horizon_length, stage_lengths, stage_times, terminal_stiffness
from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.errors import ParameterError

__all__ = ["DoMpcController", "import_do_mpc", "mpc_qp_defaults"]

FloatArray = npt.NDArray[np.float64]

_FOREIGN_OPTIONS = frozenset({"shield", "gm", "helly", "idm"})
_MIRRORED = ("w_u", "w_gap", "w_v", "w_a", "terminal_gain_reg", "w_cruise_v", "w_cruise_a", "slack_lin",
             "slack_quad", "time_gap_margin", "slope_speed_step", "leader_accel_time")
_BIG = 1e6  # stands in for an infinite bound in a stage parameter (IPOPT dislikes inf in g)

# Stage parameters, in model order.
_TVP = ("dxl", "vl", "al", "sref", "slope", "wg", "wv", "wa", "alo", "ahi", "jl", "follow", "vset")


def mpc_qp_defaults() -> dict[str, float]:
    """mpc-qp's defaults of the mirrored options (weights, slacks, margin, slope step, prediction) as floats."""
    from mpc_acc.controllers.mpc_qp import MpcQpOptions

    defaults = MpcQpOptions().to_dict()
    return {k: float(defaults[k]) for k in _MIRRORED}


def import_do_mpc() -> Any:
    """Import do-mpc with its optional-feature warnings silenced.

    Returns
    -------
    module
        The ``do_mpc`` module.

    Raises
    ------
    ParameterError
        If do-mpc is not installed.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
    except ImportError as exc:
        raise ParameterError(
            "the do-mpc reference controller needs do-mpc (pip install 'do-mpc>=5'; "
            f"the optional 'bench' dependency): {exc}"
        ) from None
    return do_mpc


class DoMpcController(Controller):
    """mpc-qp's regulation-mode OCP, transcribed with do-mpc and solved by IPOPT.

    Parameters
    ----------
    config : ControllerConfig
        ``dt``, ``horizon`` (N), limits, Eq. 12 parameters, ``v_set``,
        ``detection_range``; see the module docstring for ``options``.

    Raises
    ------
    ParameterError
        If do-mpc is not importable or an option is invalid.

    Attributes
    ----------
    failures : int
        Steps on which IPOPT did not succeed.
    fallbacks : int
        Steps whose command came from a fallback.
    last_plan : dict or None
        The newest successful plan: ``t`` (N+1), ``gap``, ``v``, ``a`` (N+1)
        and ``jerk`` (N) as arrays.
    """

    name = "do-mpc"

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        self._do_mpc = import_do_mpc()
        opts: dict[str, Any] = dict(mpc_qp_defaults())
        opts.update(headway="tangent", grid=None, tol=1e-8, max_iter=500, ipopt={})
        own = {k: v for k, v in config.options.items() if k not in _FOREIGN_OPTIONS}
        unknown = sorted(set(own) - set(opts))
        if unknown:
            raise ParameterError(
                f"controller.options {unknown} unknown for do-mpc (allowed: {', '.join(sorted(opts))})"
            )
        for key, val in own.items():
            if key == "headway":
                if val not in ("tangent", "exact"):
                    raise ParameterError(f"controller.options.headway = {val!r} unknown (allowed: tangent, exact)")
                opts[key] = val
            elif key == "grid":
                if val not in ("mpc-qp", "mpc-nlp"):
                    raise ParameterError(f"controller.options.grid = {val!r} unknown (allowed: mpc-qp, mpc-nlp)")
                opts[key] = val
            elif key == "ipopt":
                if not isinstance(val, dict):
                    raise ParameterError(f"controller.options.ipopt = {val!r} must be a dict of IPOPT options")
                opts[key] = dict(val)
            else:
                if isinstance(val, bool) or not isinstance(val, (int, float)) or math.isnan(val) or val < 0.0:
                    raise ParameterError(f"controller.options.{key} = {val!r} out of range (allowed: >= 0)")
                if key != "leader_accel_time" and not math.isfinite(val):
                    raise ParameterError(f"controller.options.{key} = {val!r} out of range (allowed: finite)")
                opts[key] = float(val)
        if opts["grid"] is None:
            opts["grid"] = "mpc-nlp" if opts["headway"] == "exact" else "mpc-qp"
        if not (0.0 < opts["tol"] < 1e-2) or opts["max_iter"] < 1:
            raise ParameterError("controller.options: tol in (0, 0.01) and max_iter >= 1 required")
        for name in ("d", "d_l"):
            val = getattr(config, name)
            if not (math.isfinite(val) and val > 0.0):
                raise ParameterError(f"controller.{name} = {val!r} out of range (allowed: > 0 m/s^2)")
        self._opt = opts
        lim = config.limits
        self._tg_plan = float(lim.time_gap) + opts["time_gap_margin"] if lim.time_gap > 0.0 else 0.0
        self._jl_const = lim.jerk_is_constant
        self._jl0 = float(lim.jerk_values[0])
        self.failures = 0
        self.fallbacks = 0
        self.last_plan: dict[str, FloatArray] | None = None
        self._build()
        self._reset_state()

    # ------------------------------------------------------------------ setup

    def _build(self) -> None:
        """Build the do-mpc model and MPC once."""
        do_mpc = self._do_mpc
        cfg, o = self.config, self._opt
        N, h = cfg.horizon, cfg.dt
        self._N = N
        model = do_mpc.model.Model("discrete")
        gap = model.set_variable("_x", "gap")
        v = model.set_variable("_x", "v")
        a = model.set_variable("_x", "a")
        u = model.set_variable("_u", "u")
        s_tg = model.set_variable("_u", "s_tg")
        s_v = model.set_variable("_u", "s_v")
        p = {name: model.set_variable("_tvp", name) for name in _TVP}
        gap_n = gap + p["dxl"] - (v * h + a * h**2 / 2 + u * h**3 / 6)
        v_n = v + a * h + u * h**2 / 2
        a_n = a + u * h
        model.set_rhs("gap", gap_n)
        model.set_rhs("v", v_n)
        model.set_rhs("a", a_n)
        model.setup()
        # setup() replaces the symbols: rebuild the expressions from the model's own.
        gap, v, a = model.x["gap"], model.x["v"], model.x["a"]
        u, s_tg, s_v = model.u["u"], model.u["s_tg"], model.u["s_v"]
        p = {name: model.tvp[name] for name in _TVP}
        gap_n = gap + p["dxl"] - (v * h + a * h**2 / 2 + u * h**3 / 6)
        v_n = v + a * h + u * h**2 / 2
        a_n = a + u * h

        if o["headway"] == "exact":
            S = target_headway(v_n, p["vl"], cfg.P, cfg.tau_d, cfg.d, cfg.d_l)
        else:
            S = p["sref"] + p["slope"] * (v_n - p["vl"])
        e_g = gap_n - S
        lterm = (o["w_u"] * h * u**2 + p["wg"] * e_g**2 + p["wv"] * (v_n - p["vl"]) ** 2
                 + p["wa"] * (a_n - p["al"]) ** 2 + o["slack_lin"] * (s_tg + s_v)
                 + o["slack_quad"] * (s_tg**2 + s_v**2))

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = N
        mpc.settings.t_step = h
        mpc.settings.n_robust = 0
        mpc.settings.open_loop = False
        mpc.settings.store_full_solution = False
        mpc.settings.store_lagr_multiplier = False
        ipopt = {"print_level": 0, "sb": "yes", "tol": o["tol"], "max_iter": int(o["max_iter"]), **o["ipopt"]}
        mpc.settings.nlpsol_opts = {"print_time": False, **{f"ipopt.{k}": val for k, val in ipopt.items()}}
        mpc.set_objective(mterm=0.0 * v, lterm=lterm)
        mpc.set_rterm(u=0.0, s_tg=0.0, s_v=0.0)
        if self._jl_const and math.isfinite(self._jl0):
            mpc.bounds["lower", "_u", "u"] = -self._jl0
            mpc.bounds["upper", "_u", "u"] = self._jl0
        elif not self._jl_const:
            mpc.set_nl_cons("jerk_hi", u - p["jl"], ub=0.0)
            mpc.set_nl_cons("jerk_lo", -u - p["jl"], ub=0.0)
        mpc.bounds["lower", "_u", "s_tg"] = 0.0
        mpc.bounds["lower", "_u", "s_v"] = 0.0
        mpc.set_nl_cons("acc_lo", p["alo"] - a_n, ub=0.0)
        mpc.set_nl_cons("acc_hi", a_n - p["ahi"], ub=0.0)
        mpc.set_nl_cons("v_pos", -v_n, ub=0.0)
        mpc.set_nl_cons("time_gap", -(p["follow"] * (gap_n - self._tg_plan * v_n) + s_tg), ub=0.0)
        mpc.set_nl_cons("v_set", v_n - s_v - p["vset"], ub=0.0)

        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda _t: self._tvp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mpc.setup()
        self._mpc = mpc
        # Flat indices of the plan in the optimiser's variable vector, and of the stage
        # parameters in the tvp structure (filled as one array each step).
        f = mpc._opt_x.f
        self._ix = {name: np.asarray(f["_x", :, 0, -1, name], dtype=np.intp) for name in ("gap", "v", "a")}
        self._iu = np.asarray(f["_u", :, 0, "u"], dtype=np.intp)
        ft = self._tvp.f
        self._itvp = {name: np.asarray(ft["_tvp", :N, name], dtype=np.intp) for name in _TVP}
        self._tvp_vals = np.zeros(self._tvp.shape[0])
        # The stage grid exactly as the mirrored controller builds it in regulation mode (the
        # common stage_lengths over T_h = N dt, then a cumulative sum; mpc-nlp then sets the last
        # time to T_h exactly, mpc-qp keeps the sum), not h * arange(N + 1): they differ by
        # rounding (1e-16 s), and the leader prediction is discontinuous in time where a
        # braking leader stops (its acceleration a_l jumps to 0 at t_stop). When t_stop falls
        # on a stage end, which it does every step of the leader's last N dt of braking at
        # 10 Hz, the rounding decides whether that stage's target is a_l or 0: measured on
        # stop_and_go at N = 10, t = 14 s (t_stop = 1.0 = T; mpc-qp's last time is
        # 0.9999999999999999), a first-jerk difference of 1.2 m/s^3 against mpc-qp and 5e-3
        # m/s^2 in the closed-loop min_accel; with mpc-qp's grid against mpc-nlp, 0.73 m/s^3
        # and 1.7e-2 m/s^2.
        T_h = horizon_length(0.0, N, h)
        self._T = T_h
        self._hs: FloatArray = stage_lengths(T_h, N, h)
        self._tk: FloatArray = stage_times(self._hs, t_end=T_h if o["grid"] == "mpc-nlp" else None)
        self._hw = Headway.from_config(cfg)

    # -------------------------------------------------------------- interface

    def _reset_state(self) -> None:
        self._last_plan_step = 0
        self._step_no = 0
        self._started = False

    def reset(self, obs: Observation) -> None:
        """Start a new run: forget the last plan and the solver's warm start."""
        self._reset_state()
        self.last_plan = None
        self.failures = 0
        self.fallbacks = 0

    def _jerk_limit(self, v: FloatArray) -> FloatArray:
        if self._jl_const:
            return np.full_like(v, self._jl0)
        return np.asarray(self.config.limits.jerk_limit(v), dtype=float)

    def _stage_params(self, obs: Observation, leader: bool) -> None:
        """Fill the tvp vector for this observation (the same data mpc-qp's QP gets)."""
        cfg, o, N = self.config, self._opt, self._N
        tk = self._tk
        hs = self._hs.copy()
        vals = self._tvp_vals

        def put(name: str, val: npt.ArrayLike) -> None:
            vals[self._itvp[name]] = val

        if leader:
            xl, vl, al = leader_prediction(obs.v_l, obs.a_l, tk, o["leader_accel_time"])
            vl1 = vl[1:]
            put("dxl", np.diff(xl))
            put("vl", vl1)
            put("al", al[1:])
            hw = self._hw
            put("sref", hw.equilibrium(vl1))
            step = o["slope_speed_step"]
            vq = round(max(obs.v_l, 0.0) / step) * step if step > 0.0 else vl1
            put("slope", hw.slope(np.asarray(vq)))
            kg, kv, ka = terminal_stiffness(self._T, o["terminal_gain_reg"])
            wg, wv, wa = o["w_gap"] * hs, o["w_v"] * hs, o["w_a"] * hs
            wg[-1] += kg
            wv[-1] += kv
            wa[-1] += ka
            put("follow", 1.0)
        else:
            put("dxl", 0.0)
            put("vl", cfg.v_set)
            put("al", 0.0)
            put("sref", 0.0)
            put("slope", 0.0)
            wg, wv, wa = np.zeros(N), o["w_cruise_v"] * hs, o["w_cruise_a"] * hs
            put("follow", 0.0)
        put("wg", wg)
        put("wv", wv)
        put("wa", wa)
        put("vset", cfg.v_set)
        lim = cfg.limits
        v0, a0 = obs.v, obs.a
        prev = self.last_plan
        if self._jl_const:
            jla = np.full(N, self._jl0)
        else:
            # Jerk limit at the largest planned speed of each stage (previous plan, else v0 held).
            vbar = np.interp(obs.t + tk, prev["t"], prev["v"]) if prev is not None else np.full(N + 1, v0)
            jla = self._jerk_limit(np.maximum(vbar[:-1], vbar[1:]))
        reach = np.cumsum(np.where(np.isfinite(jla), jla, np.inf) * hs)
        put("alo", np.clip(np.minimum(lim.a_min, a0 + reach), -_BIG, _BIG))
        put("ahi", np.clip(np.maximum(lim.a_max, a0 - reach), -_BIG, _BIG))
        put("jl", np.minimum(jla, _BIG))
        self._tvp.master = _dm(vals)

    def step(self, obs: Observation) -> Command:
        """The first planned jerk for the step starting at ``obs.t`` (never NaN)."""
        cfg = self.config
        self._step_no += 1
        v0 = obs.v if math.isfinite(obs.v) else 0.0
        a0 = obs.a if math.isfinite(obs.a) else 0.0
        leader = obs.has_leader and obs.gap <= cfg.detection_range
        gap0 = obs.gap if leader else 0.0
        obs_c = Observation(t=obs.t, v=max(v0, 0.0), a=a0, gap=gap0, v_l=obs.v_l, a_l=obs.a_l)
        self._stage_params(obs_c, leader)
        mpc = self._mpc
        x0 = np.array([gap0, v0, a0])
        if not self._started:
            mpc.x0 = x0
            mpc.u0 = np.zeros(3)
            mpc.set_initial_guess()
            self._started = True
        info: dict[str, Any] = {"leader": "leader" if leader else "free", "t_rem": 0.0}
        ok = False
        t0 = time.perf_counter()
        try:
            u0 = float(np.asarray(mpc.make_step(x0)).ravel()[0])
            stats = mpc.solver_stats
            ok = bool(stats.get("success", False)) and math.isfinite(u0)
            info.update(status=str(stats.get("return_status", "")), iterations=int(stats.get("iter_count", -1)),
                        solve_time_s=time.perf_counter() - t0)
        except Exception as exc:  # a solver problem must never escape step()
            info.update(status=f"{type(exc).__name__}: {exc}", iterations=-1, solve_time_s=0.0)
        if ok:
            z = np.asarray(mpc.opt_x_num_unscaled.master).ravel()
            self.last_plan = {"t": obs.t + self._tk, "gap": z[self._ix["gap"]], "v": z[self._ix["v"]],
                              "a": z[self._ix["a"]], "jerk": z[self._iu]}
            self._last_plan_step = self._step_no
            mode = "follow" if leader else "cruise"
            info["mode"] = mode
            return Command(jerk=self._clip(u0, v0, a0), mode=mode, solver_ok=True, fallback=False, info=info)
        self.failures += 1
        self.fallbacks += 1
        info["mode"] = "fallback"
        jerk = self._fallback(obs.t, v0, a0, obs.gap if leader else math.inf, obs.v_l)
        return Command(jerk=self._clip(jerk, v0, a0), mode="fallback", solver_ok=False, fallback=True, info=info)

    def _fallback(self, t: float, v: float, a: float, gap: float, v_l: float) -> float:
        """Previous plan continued, else mpc-qp's bounded braking law."""
        prev = self.last_plan
        if prev is not None and self._step_no - self._last_plan_step < self._N:
            idx = int(np.searchsorted(prev["t"], t + 1e-9, side="right")) - 1
            if 0 <= idx < self._N and math.isfinite(float(prev["jerk"][idx])):
                return float(prev["jerk"][idx])
        jl = float(self._jerk_limit(np.array([max(v, 0.0)]))[0])
        return braking_jerk(v, a, gap, v_l, jl, self.config)

    def _clip(self, jerk: float, v: float, a: float) -> float:
        """mpc-qp's clip: the accelerations reachable in one step, then the jerk limit."""
        jl = float(self._jerk_limit(np.array([max(v, 0.0)]))[0])
        return clip_jerk(jerk, a, jl, self.config)


def _dm(vals: FloatArray) -> Any:
    """A CasADi column DM of ``vals``."""
    import casadi as ca

    return ca.DM(vals)
