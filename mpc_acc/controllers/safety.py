"""A safety shield for jerk-commanding controllers: a braking certificate and an emergency mode.

The claim
---------
Let ``D = -a_min`` and ``J`` be the profile's deceleration and jerk limits, and
let the leader never decelerate harder than ``D_l <= D`` (the *envelope*;
``ShieldConfig.leader_decel``, default ``D``). Call a state *safe* when, if
from now on the leader braked at ``D_l`` to a stop and the follower braked at
the jerk limit ``J`` to ``-D`` and held it to a stop, the gap would never fall
below ``s_min`` (:func:`braking_margin` computes that minimum). The shield
accepts the inner controller's jerk only if the state after one step is still
safe (against a leader that starts braking now); otherwise it commands the
braking law itself. Braking keeps a safe state safe (the braking trajectory
from the next state is the tail of the current one), so:

* if the initial state is safe and the leader stays inside the envelope, the
  gap never falls below ``s_min`` (no collision), and every command respects
  the comfort limits (acceleration in ``[a_min, a_max]``, ``|jerk| <= J``);
* outside the envelope the shield first brakes within the comfort limits
  (a cut-in closer than safe, behind a leader that is not braking hard, needs
  no more). It enters **emergency** mode only when comfort braking would not
  keep ``s_min - brake_tol`` against the leader's *current* deceleration (a
  leader braking harder than ``D_l``; every certificate of the step is then
  taken against the observed deceleration, ``max(D_l, -a_l)``): it then brakes with ``a_emergency``
  (default -9 m/s^2) and ``j_emergency`` (default 30 m/s^3), beyond the comfort
  limits, until comfort braking suffices again. Emergency steps are counted
  and reported; they never produce NaN.

The discrete loop realises the ramp with whole steps of jerk ``-J`` and one
partial step, which loses at most ``J dt^3 / 6`` per ramp against the
continuous ramp; ``s_min`` absorbs it (the margin test adds ``J dt^3``).

The exact certificate is a minimum over a handful of candidate times (~7
microseconds of Python, ~0.4 compiled). Most steps are far from the
boundary, so the shield first tries :func:`braking_margin_bound`, a closed-form
lower bound of it (proved in docs/safety.md); only when the bound does not
already reach ``s_min`` is the exact minimum computed. Every accept/refuse
decision is the one the exact certificate alone would take. With numba both
run compiled where the limits are constants (a constant finite jerk limit),
from the same source, bit for bit the Python values.
"""

from __future__ import annotations

import importlib.util
import math
import types
from dataclasses import dataclass
from typing import Any

from mpc_acc.controllers.base import Command, Controller, Observation
from mpc_acc.controllers.common.commands import brake_jerk, braking_jerk
from mpc_acc.controllers.common.compiled import direct
from mpc_acc.controllers.options import Options, option
from mpc_acc.limits import LimitProfile

__all__ = ["SafetyShield", "ShieldConfig", "brake_jerk", "braking_margin", "braking_margin_bound"]


@dataclass(frozen=True)
class ShieldConfig(Options):
    """Settings of the shield (SI units).

    Attributes
    ----------
    s_min : float
        Smallest gap the certificate keeps [m].
    leader_decel : float or None
        Envelope: the hardest leader deceleration assumed [m/s^2]; default the
        profile's ``-a_min``.
    a_emergency : float
        Deceleration used in emergency mode [m/s^2] (negative).
    j_emergency : float
        Jerk limit in emergency mode [m/s^3].
    brake_tol : float
        How far below ``s_min`` the certificate of the braking law may fall
        before emergency mode [m].
    hold_s : float
        How long a vehicle that vanishes from the sensor, or whose gap jumps
        up, is still assumed there (braking at ``D_l``) [s].
    jump_tol : float
        A gap larger than that track's prediction by more than this counts as
        a jump [m].
    """

    s_min: float = option(2.0, lo=0.0, hi=100.0, doc="smallest gap the certificate keeps [m]")
    leader_decel: float | None = option(None, doc="hardest leader deceleration assumed [m/s^2] (default -a_min)")
    a_emergency: float = option(-9.0, lo=-15.0, hi=0.0, hi_open=True, doc="emergency deceleration [m/s^2]")
    j_emergency: float = option(30.0, lo=0.0, hi=1000.0, lo_open=True, doc="emergency jerk limit [m/s^3]")
    brake_tol: float = option(0.5, lo=0.0, hi=100.0, doc="braking-law shortfall before emergency [m]")
    hold_s: float = option(3.0, lo=0.0, hi=60.0, doc="how long a vanished or jumping track is still assumed [s]")
    jump_tol: float = option(2.0, lo=0.0, hi=1000.0, doc="gap jump over the track's prediction that counts as one [m]")


def braking_margin(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_l: float) -> float:
    """Smallest gap if the leader braked at ``D_l`` from now and the follower braked at its limits.

    The follower ramps its acceleration to ``-D = a_min`` at the jerk limit
    ``J(v)`` and holds it to a stop; the leader decelerates at ``D_l`` to a
    stop. The gap is piecewise polynomial in time, so its minimum is found
    exactly among the ends, the phase changes and the roots of the relative
    speed (scalar arithmetic: :func:`_margin_exact`, which the shield runs
    compiled).

    Parameters
    ----------
    gap, v, a, v_l : float
        Headway [m], follower speed [m/s] and acceleration [m/s^2], leader speed [m/s].
    lim : LimitProfile
        Follower's comfort limits (``a_min`` and the jerk limit at ``v``).
    D_l : float
        Leader's deceleration [m/s^2], > 0.

    Returns
    -------
    float
        The smallest gap [m]; ``gap`` itself when a limit is not finite, NaN when
        the speed or the acceleration is NaN.
    """
    D = -lim.a_min
    J = lim.jerk_limit_at(v)
    if not (math.isfinite(D) and math.isfinite(J)):
        return gap
    return _margin_exact(gap, v, a, v_l, D, J, D_l)


def braking_margin_bound(gap: float, v: float, a: float, v_l: float, lim: LimitProfile, D_l: float,
                         J: float | None = None) -> float:
    """A cheap lower bound of :func:`braking_margin` (same arguments, same braking model).

    The gap of the braking model at the two ends of the follower's braking,
    ``min(g(0), g(t_stop))``, with the leader braking at ``max(D_l, D)``
    instead of ``D_l`` (pointwise no farther), minus a rounding slack of
    ``1e-9`` relative to the distances involved. docs/safety.md proves that
    this is ``<= braking_margin(...)`` for every state: against a leader
    braking at least as hard as ``D``, the relative speed only grows while the
    leader moves and the gap only shrinks after it stops, so the gap has no
    interior minimum. NaN or infinite when an input is; callers must treat
    only a finite value as a proof. ``J``, when given, is ``lim.jerk_limit_at(v)``
    already known to the caller (a constant jerk limit).
    """
    D = -lim.a_min
    if J is None:
        J = lim.jerk_limit_at(v)
    if not (math.isfinite(D) and math.isfinite(J)):
        return gap
    return _margin_bound(gap, v, a, v_l, D, J, D_l)


# The shield's cheap path, as scalar functions of floats only: the shield runs them compiled
# (_compiled_bound) when numba is there, the same source in the same operation order, so the
# compiled bound is bit for bit the Python one (powers are math.pow, which numba lowers to the
# same libm pow as Python's ``**``; numba's own ``x**3`` multiplies and rounds differently).


def _margin_bound(gap: float, v: float, a: float, v_l: float, D: float, J: float, D_l: float) -> float:
    """:func:`braking_margin_bound` for finite ``D = -a_min`` and ``J``."""
    D_b = D_l if D_l >= D else D
    # max(x, c) is "c if c > x else x" and min(x, c) "c if c < x else x" (the builtins' order,
    # so also for -0.0 and NaN), written out: this runs on every shielded step.
    if 0.0 > v:
        v = 0.0
    if 0.0 > v_l:
        v_l = 0.0
    if -D > a:
        a = -D
    # The follower's stop, as in braking_margin: ramp to -D, then hold it.
    t_r = (a + D) / J
    t_s = (a + math.sqrt(a * a + 2.0 * J * v)) / J
    if not t_s > 0.0:
        t_s = 0.0
    if t_s <= t_r:
        x_f = v * t_s + 0.5 * a * t_s * t_s - J * math.pow(t_s, 3.0) / 6.0
        t_f = t_s
    else:
        v_r = v + a * t_r - 0.5 * J * t_r * t_r
        x_f = v * t_r + 0.5 * a * t_r * t_r - J * math.pow(t_r, 3.0) / 6.0 + 0.5 * v_r * v_r / D
        t_f = t_r + (0.0 if 0.0 > v_r else v_r) / D
    t_lc = v_l / D_b
    tl = t_lc if t_lc < t_f else t_f
    x_l = v_l * tl - 0.5 * D_b * tl * tl
    end = gap + x_l - x_f
    return (end if end < gap else gap) - 1e-9 * (1.0 + abs(gap) + abs(x_f) + abs(x_l))


def _roots(c2: float, c1: float, c0: float) -> tuple[int, float, float]:
    """Real roots of ``c2 t^2 + c1 t + c0`` as ``(count, first, second)`` (linear or constant when ``c2`` vanishes)."""
    if abs(c2) < 1e-15:
        if abs(c1) > 1e-15:
            return 1, -c0 / c1, math.nan
        return 0, math.nan, math.nan
    disc = c1 * c1 - 4.0 * c2 * c0
    if disc < 0.0:
        return 0, math.nan, math.nan
    sq = math.sqrt(disc)
    q = -0.5 * (c1 + (sq if c1 >= 0.0 else -sq))
    if q != 0.0:
        return 2, q / c2, c0 / q
    return 1, q / c2, math.nan


def _gap_at(t: float, gap: float, v: float, a: float, v_l: float, D: float, J: float, D_l: float, t_r: float,
            t_fs: float, v_r: float, x_r: float, t_l: float) -> float:
    """The braking model's gap at time ``t`` (:func:`_margin_exact`'s phases)."""
    if t <= t_r:
        x_f = v * t + 0.5 * a * t * t - J * math.pow(t, 3.0) / 6.0
    else:
        tau = (t_fs if t_fs < t else t) - t_r
        x_f = x_r + v_r * tau - 0.5 * D * tau * tau
    tl = t_l if t_l < t else t
    return gap + v_l * tl - 0.5 * D_l * tl * tl - x_f


def _lower(best: float, have: bool, t: float, gap: float, v: float, a: float, v_l: float, D: float, J: float,
           D_l: float, t_r: float, t_fs: float, v_r: float, x_r: float, t_l: float) -> tuple[float, bool]:
    """One candidate time of the minimum: the builtin ``min``'s rule (the first of equal values)."""
    if not (0.0 <= t <= t_fs):
        return best, have
    g = _gap_at(t, gap, v, a, v_l, D, J, D_l, t_r, t_fs, v_r, x_r, t_l)
    if not have or g < best:
        return g, True
    return best, True


def _margin_exact(gap: float, v: float, a: float, v_l: float, D: float, J: float, D_l: float) -> float:
    """:func:`braking_margin` for finite ``D = -a_min`` and ``J`` (NaN when no candidate time is left).

    Written out from the builtins (``max``, ``min`` over the candidates, ``**``
    as ``math.pow``) in their order, so that its compiled copy returns the same
    value bit for bit.
    """
    if 0.0 > v:
        v = 0.0
    if 0.0 > v_l:
        v_l = 0.0
    if -D > a:
        a = -D  # braking harder than -D already: counting it as -D is conservative
    t_r = (a + D) / J
    disc = a * a + 2.0 * J * v
    # Clamped at 0: at standstill with a denormal deceleration (a = -1e-200, a*a underflows)
    # the root comes out a hair negative and no candidate time would be left.
    if disc >= 0.0:
        t_stop_ramp = (a + math.sqrt(disc)) / J
        if not t_stop_ramp > 0.0:
            t_stop_ramp = 0.0
    else:
        t_stop_ramp = math.inf
    if t_stop_ramp <= t_r:
        t_r = t_fs = t_stop_ramp
        v_r = x_r = 0.0
    else:
        v_r = v + a * t_r - 0.5 * J * t_r * t_r
        x_r = v * t_r + 0.5 * a * t_r * t_r - J * math.pow(t_r, 3.0) / 6.0
        t_fs = t_r + v_r / D
    t_l = v_l / D_l
    p = (gap, v, a, v_l, D, J, D_l, t_r, t_fs, v_r, x_r, t_l)
    # The candidates: the ends, the roots of the relative speed v_f - v_l on [0, t_r] with the
    # leader braking (-J/2 t^2 + (a + D_l) t + (v - v_l)) and stopped (-J/2 t^2 + a t + v), its
    # root on the hold phase (linear), the phase changes.
    best, have = _lower(math.nan, False, 0.0, *p)
    best, have = _lower(best, have, t_fs, *p)
    n, r0, r1 = _roots(-0.5 * J, a + D_l, v - v_l)
    if n > 0:
        best, have = _lower(best, have, r0, *p)
    if n > 1:
        best, have = _lower(best, have, r1, *p)
    n, r0, r1 = _roots(-0.5 * J, a, v)
    if n > 0:
        best, have = _lower(best, have, r0, *p)
    if n > 1:
        best, have = _lower(best, have, r1, *p)
    n, r0, r1 = _roots(0.0, D_l - D, v_r - v_l + D_l * t_r)
    if n > 0:
        best, have = _lower(best, have, t_r + r0, *p)
    best, have = _lower(best, have, t_r, *p)
    best, have = _lower(best, have, t_l, *p)
    return best


def _next_state(gap: float, v: float, a: float, v_l: float, jerk: float, D_l: float, dt: float, dt2: float,
                dt3: float) -> tuple[float, float, float, float]:
    """``(gap, v, a, v_l)`` after one step of ``jerk``, the leader braking at ``D_l`` from now.

    In the plant's coordinates: the car stops and stays within the step when its
    speed would go negative.
    """
    v1 = v + a * dt + 0.5 * jerk * dt * dt
    a1 = a + jerk * dt
    if v1 < 0.0:  # the plant stops inside the step
        v1, a1 = 0.0, 0.0
    dx_f = v * dt + 0.5 * a * dt2 + jerk * dt3 / 6.0
    if dx_f < 0.0:
        dx_f = 0.0
    dx_l, v_l1 = _leader_step(v_l, D_l, dt)
    return gap + dx_l - dx_f, v1, a1, v_l1


def _leader_step(v_l: float, D_l: float, dt: float) -> tuple[float, float]:
    """Distance and speed after one step of a leader braking at ``D_l`` to a stop."""
    # The builtins' max(x, 0.0) and min(dt, x), written out (the same result for -0.0 and NaN).
    v_lp = 0.0 if 0.0 > v_l else v_l
    t_l = v_lp / D_l
    if not t_l < dt:
        t_l = dt
    dx_l = v_lp * t_l - 0.5 * D_l * math.pow(t_l, 2.0)
    v_l1 = v_l - D_l * dt
    if 0.0 > v_l1:
        v_l1 = 0.0
    return dx_l, v_l1


def _next_margin_bound(gap: float, v: float, a: float, v_l: float, jerk: float, D_l: float, dt: float, dt2: float,
                       dt3: float, D: float, J: float, allowance: float) -> float:
    """The cheap test's value: the bound at the state after one step of ``jerk``, minus ``allowance``."""
    gap1, v1, a1, v_l1 = _next_state(gap, v, a, v_l, jerk, D_l, dt, dt2, dt3)
    return _margin_bound(gap1, v1, a1, v_l1, D, J, D_l) - allowance


_COMPILED: Any = None


def _compiled() -> Any:
    """The shield's scalar tests compiled (numba, cached on disk), or None without numba.

    A namespace of :func:`_next_margin_bound` (``bound``) and :func:`_margin_exact`
    (``exact``), compiled from copies of the functions whose globals name the
    compiled callees: the module's own functions stay Python (the fallback, and
    the oracle the tests compare the compiled ones with).
    """
    global _COMPILED
    if _COMPILED is None:
        if importlib.util.find_spec("numba") is None:
            _COMPILED = False
        else:
            import numba

            jit = numba.njit(cache=True, nogil=True)
            g = dict(globals())
            for name in ("_margin_bound", "_leader_step", "_next_state", "_next_margin_bound", "_roots", "_gap_at",
                         "_lower", "_margin_exact"):
                f = globals()[name]
                g[name] = jit(types.FunctionType(f.__code__, g, name))
            bound, exact = g["_next_margin_bound"], g["_margin_exact"]
            bound(40.0, 20.0, 0.0, 20.0, 0.0, 3.0, 0.1, 0.01, 0.001, 3.0, 2.5, 0.0025)  # compile or load now
            exact(40.0, 20.0, 0.0, 20.0, 3.0, 2.5, 3.0)
            # Called without the dispatch: the shield passes floats only, the types of the calls above.
            _COMPILED = types.SimpleNamespace(bound=direct(bound), exact=direct(exact))
    return _COMPILED or None


def _compiled_bound() -> Any:
    """:func:`_next_margin_bound` compiled, or None without numba (:func:`_compiled`)."""
    c = _compiled()
    return c.bound if c is not None else None


def _compiled_exact() -> Any:
    """:func:`_margin_exact` compiled, or None without numba (:func:`_compiled`)."""
    c = _compiled()
    return c.exact if c is not None else None


def _peak_displacement(v: float, a: float, jerk: float, dt: float) -> float:
    """Largest ``v t + a t^2/2 + jerk t^3/6`` over ``t`` in ``[0, dt]`` (>= 0: it is 0 at ``t = 0``).

    The free triple integrator's farthest point within a step: an upper bound
    of where a vehicle whose speed is that polynomial's derivative until it
    stops (and then stays) can be at the end of the step.
    """
    def x(t: float) -> float:
        return v * t + 0.5 * a * t * t + jerk * t**3 / 6.0

    n, r0, r1 = _roots(0.5 * jerk, a, v)
    cand = [0.0, dt, *(r for r in (r0, r1)[:n] if 0.0 < r < dt)]
    return max(x(t) for t in cand)


class SafetyShield(Controller):
    """Wrap a jerk-commanding controller with the braking certificate (see the module docstring).

    Parameters
    ----------
    inner : Controller
        The controller whose commands are checked.
    shield : ShieldConfig, optional
        Shield settings.
    """

    def __init__(self, inner: Controller, shield: ShieldConfig | None = None) -> None:
        super().__init__(inner.config)
        self.inner = inner
        self.shield = shield or ShieldConfig()
        self.name = inner.name
        lim = inner.config.limits
        self.D_l = self.shield.leader_decel if self.shield.leader_decel is not None else -lim.a_min
        self.overrides = 0
        self.emergencies = 0
        self.clipped = 0
        self.bad_observations = 0
        self.nan_commands = 0
        self.held_steps = 0
        self.cheap_hits = 0
        self.exact_checks = 0
        self._track: tuple[float, float, float] | None = None  # (age s, gap m, v_l m/s)
        self._last_va = (0.0, 0.0)
        self._emergency = False
        # With an actuator lag the shield sees the lag model's state (LagCompensation): its
        # one-step prediction must then bound a model whose speed may be negative.
        self._model_coordinates = inner.config.actuator_lag > 0.0
        # The per-step constants: the jerk limit when it does not depend on speed (jerk_limit_at
        # returns exactly that value at every speed then), dt's powers, whether the comfort
        # limits are finite (the shield passes every command through when they are not).
        dt = inner.config.dt
        self._J_const = float(lim.jerk_values[0]) if lim.jerk_is_constant else None
        self._dt, self._dt2, self._dt3 = dt, dt**2, dt**3
        self._limits_finite = math.isfinite(-lim.a_min) and (self._J_const is None or math.isfinite(self._J_const))
        # The cheap test compiled (_compiled_bound) where its inputs are plain floats: a constant
        # finite jerk limit, finite limits and the plant's coordinates (not the lag model's).
        self._D = -lim.a_min
        self._a_min, self._a_max = lim.a_min, lim.a_max
        self._s_min = self.shield.s_min
        self._range = inner.config.detection_range
        self._hold_s, self._jump_tol = self.shield.hold_s, self.shield.jump_tol
        self._allowance = self._J_const * self._dt3 if self._J_const is not None else math.nan
        self._bound = _compiled_bound() if (self._J_const is not None and self._limits_finite
                                            and not self._model_coordinates) else None
        # The exact certificate compiled where its limits are the same floats every step (a
        # constant finite jerk limit, finite a_min), in either coordinates.
        self._exact = _compiled_exact() if (self._J_const is not None and self._limits_finite) else None

    @property
    def failures(self) -> int:
        """The inner controller's solver failures."""
        return int(getattr(self.inner, "failures", 0))

    @property
    def deadline_misses(self) -> int:
        """The inner controller's steps whose solve did not finish within its time budget."""
        return int(getattr(self.inner, "deadline_misses", 0))

    @property
    def prepared(self) -> int:
        """The inner controller's steps prepared between steps (mpc-qp's ``prepare``)."""
        return int(getattr(self.inner, "prepared", 0))

    @property
    def prepare_failures(self) -> int:
        """The inner controller's preparations that found no answer."""
        return int(getattr(self.inner, "prepare_failures", 0))

    @property
    def ipm_certified(self) -> int:
        """The inner controller's steps answered by a certified prepared answer (mpc-qp's ``ipm_certify``)."""
        return int(getattr(self.inner, "ipm_certified", 0))

    @property
    def fallbacks(self) -> int:
        """The inner controller's fallbacks, plus the shield's replacements of non-finite commands."""
        return int(getattr(self.inner, "fallbacks", 0)) + self.nan_commands

    def reset(self, obs: Observation) -> None:
        """Reset the inner controller and the counters."""
        self.inner.reset(obs)
        self.overrides = self.emergencies = self.clipped = self.bad_observations = self.nan_commands = 0
        self.held_steps = 0
        self.cheap_hits = self.exact_checks = 0
        self._track = None
        self._last_va = (obs.v if math.isfinite(obs.v) else 0.0, obs.a if math.isfinite(obs.a) else 0.0)
        self._emergency = False

    def _safe_after(self, obs: Observation, jerk: float, D_l: float, threshold: float, cheap: bool = True) -> bool:
        """Whether the state after one step of ``jerk`` keeps the certificate at ``threshold``.

        The next state: gap, follower speed and acceleration, leader speed after one
        step of ``jerk``, against the leader's worst case over the step (it starts
        braking at ``D_l`` now). The exact test is ``braking_margin(next state) - J
        dt^3 >= threshold``. The bound is a lower bound of the exact margin
        (docs/safety.md), so a finite bound at or above ``threshold`` proves the
        exact test passes; otherwise the exact test decides, as before. ``cheap =
        False``: the compiled bound was tried already (:meth:`step`) and did not decide.
        """
        dt = self._dt
        fn = self._bound
        if fn is not None and cheap:  # the cheap test compiled: bit for bit _next_margin_bound
            bound = fn(obs.gap, obs.v, obs.a, obs.v_l, jerk, D_l, dt, self._dt2, self._dt3, self._D, self._J_const,
                       self._allowance)
            if threshold <= bound < math.inf:
                self.cheap_hits += 1
                return True
        v, a, v_l = obs.v, obs.a, obs.v_l
        if self._model_coordinates:
            # The lag model's state (mpc_acc.controllers.lag): its speed may go negative while the
            # real car still rolls, and when the car stops the model keeps a positive a_cmd.
            v1 = v + a * dt + 0.5 * jerk * dt * dt
            a1 = a + jerk * dt
            dx_f = _peak_displacement(v, a, jerk, dt)
            if v1 < 0.0:
                v1, a1 = 0.0, max(a1, 0.0)
            dx_l, v_l1 = _leader_step(v_l, D_l, dt)
            gap1 = obs.gap + dx_l - dx_f
        else:
            gap1, v1, a1, v_l1 = _next_state(obs.gap, v, a, v_l, jerk, D_l, dt, self._dt2, self._dt3)
        lim = self.config.limits
        J0 = self._J_const
        allowance = (lim.jerk_limit_at(v) if J0 is None else J0) * self._dt3
        if fn is None:
            bound = braking_margin_bound(gap1, v1, a1, v_l1, lim, D_l, J0) - allowance
            if threshold <= bound < math.inf:
                self.cheap_hits += 1
                return True
        self.exact_checks += 1
        exact = self._exact
        if exact is not None:  # braking_margin with J = J0 and D finite, compiled: bit for bit
            return exact(gap1, v1, a1, v_l1, self._D, J0, D_l) - allowance >= threshold
        return braking_margin(gap1, v1, a1, v_l1, lim, D_l) - allowance >= threshold

    def _tracked(self, obs: Observation, prev_va: tuple[float, float]) -> Observation:
        """The observation the certificate uses: the sensor's, or the held track if closer.

        A vehicle that was ahead cannot vanish or jump away within a step; for
        ``hold_s`` after it does (sensor dropout, NaN, a gap that jumps up) the
        shield assumes it is still there, braking at ``D_l`` from its last
        seen state, and uses whichever is closer. A real cut-out only costs
        caution for ``hold_s``.
        """
        dt = self._dt
        track = self._track
        if track is not None:
            age, gap, v_l = track
            # Propagate: the held leader brakes at D_l; the follower moved by its own odometry.
            # (max(x, 0.0) in the builtins' order, also for -0.0 and NaN, written out.)
            D_l = self.D_l
            dx_l = v_l * dt - 0.5 * D_l * dt * dt if v_l > 0 else 0.0
            if 0.0 > dx_l:
                dx_l = 0.0
            dx_f = prev_va[0] * dt + 0.5 * prev_va[1] * dt * dt
            if 0.0 > dx_f:
                dx_f = 0.0
            v_l1 = v_l - D_l * dt
            if 0.0 > v_l1:
                v_l1 = 0.0
            age, gap = age + dt, gap + dx_l - dx_f
        g = obs.gap
        seen = math.isfinite(g) and math.isfinite(obs.v_l) and math.isfinite(obs.a_l) \
            and g <= self._range  # obs.has_leader, inline
        hold_s = self._hold_s
        if seen and (track is None or g <= gap + self._jump_tol or age > hold_s):
            self._track = (0.0, g, obs.v_l)
            return obs
        if track is not None and age <= hold_s:
            self._track = (age, gap, v_l1)  # the propagated track (built only when it is kept)
            self.held_steps += 1
            a_l = -self.D_l if v_l1 > 0.0 else 0.0
            if seen and obs.gap < gap:
                return obs
            return Observation(obs.t, obs.v, obs.a, gap, v_l1, a_l, obs.a_cmd)
        self._track = None
        return obs

    def _sanitise(self, obs: Observation) -> Observation:
        """Replace a non-finite own speed or acceleration by the last finite one (odometry glitch)."""
        v = obs.v if math.isfinite(obs.v) else self._last_va[0]
        a = obs.a if math.isfinite(obs.a) else self._last_va[1]
        if v != obs.v or a != obs.a:
            self.bad_observations += 1
            obs = Observation(obs.t, v, a, obs.gap, obs.v_l, obs.a_l, obs.a_cmd)
        self._last_va = (v, a)
        return obs

    def idle(self, sent: Command | None = None) -> None:
        """The inner controller's work between steps (``sent``: the command that went out)."""
        self.inner.idle(sent)

    def step(self, obs: Observation) -> Command:
        """The inner command if it keeps the state safe, else the braking law (or emergency braking)."""
        prev_va = self._last_va
        if math.isfinite(obs.v) and math.isfinite(obs.a):
            self._last_va = (obs.v, obs.a)  # _sanitise's case of a finite odometry, inline
        else:
            obs = self._sanitise(obs)
        cmd = self.inner.step(obs)
        obs = self._tracked(obs, prev_va)
        if cmd.jerk is not None and not math.isfinite(cmd.jerk):
            # Never pass NaN on: brake at the comfort limit and count it. Always towards a_min
            # (inside_only=False; the laws brake only inside the target headway): the inner law
            # failed, so the shield does not trust the state it left.
            self.nan_commands += 1
            j_lim = self.config.limits.jerk_limit_at(obs.v)
            brake = braking_jerk(obs.v, obs.a, obs.gap, obs.v_l, j_lim, self.config, inside_only=False)
            cmd = Command(jerk=brake, mode="fallback", solver_ok=False, fallback=True, info=dict(cmd.info))
        if not obs.has_leader or cmd.jerk is None:
            return cmd
        jerk = cmd.jerk
        lim = self.config.limits
        dt = self._dt
        J0 = self._J_const
        if J0 is None:
            J = lim.jerk_limit_at(obs.v)
            if not math.isfinite(-lim.a_min) or not math.isfinite(J):
                return cmd
        elif self._limits_finite:
            J = J0
        else:
            return cmd
        # The comfort limits hold for every command the shield lets through. Not
        # commands.clip_jerk: when no jerk reaches the comfort band in one step (lo > hi)
        # the inner jerk is left to the certificate below instead of being forced to +-J.
        # max(-J, x) and min(J, x) in the builtins' order (also for NaN), written out.
        a = obs.a
        lo = (self._a_min - a) / dt
        if not lo > -J:
            lo = -J
        hi = (self._a_max - a) / dt
        if not hi < J:
            hi = J
        if lo <= hi and not lo <= jerk <= hi:
            self.clipped += 1
            jerk = min(max(jerk, lo), hi)
            cmd = Command(jerk=jerk, mode=cmd.mode, solver_ok=cmd.solver_ok, fallback=cmd.fallback, info=cmd.info)
        # What the leader is actually doing counts when it is worse than the envelope: a leader
        # braking harder than D_l is assumed to go on braking so to a stop (issue 13, S2: against
        # D_l alone the certificate passed while a 10 m/s^2 leader closed a 2 m gap).
        D_obs = -obs.a_l
        D_l = self.D_l
        D_cert = D_obs if D_obs > D_l else D_l  # NaN a_l: the envelope's D_l
        s_min = self._s_min
        fn = self._bound
        if fn is not None:  # _safe_after's cheap test, inline (it runs on every step)
            bound = fn(obs.gap, obs.v, a, obs.v_l, jerk, D_cert, dt, self._dt2, self._dt3, self._D, J0,
                       self._allowance)
            if s_min <= bound < math.inf:
                self.cheap_hits += 1
                self._emergency = False
                return cmd
        if self._safe_after(obs, jerk, D_cert, s_min, cheap=False):
            self._emergency = False
            return cmd
        brake = brake_jerk(obs.a, lim.a_min, J, dt)
        info: dict[str, Any] = dict(cmd.info)
        info["inner_jerk"] = jerk
        # Inside the envelope braking keeps a safe state safe; the tolerance absorbs the
        # sampling of the certificate, so the gap stays above s_min - brake_tol. Outside it
        # (a cut-in closer than safe) comfort braking is still enough unless the leader
        # brakes harder than the comfort limit right now: only then is it an emergency.
        D_now = max(-obs.a_l, 1e-3)
        floor = self.shield.s_min - self.shield.brake_tol
        if (self._safe_after(obs, brake, D_cert, floor)
                or (D_now <= self.D_l + 1e-9 and self._safe_after(obs, brake, D_now, floor))):
            self._emergency = False
            self.overrides += 1
            info["shield"] = "brake"
            return Command(jerk=brake, mode="brake", solver_ok=cmd.solver_ok, fallback=cmd.fallback, info=info)
        # Outside the envelope: comfort braking cannot keep the margin.
        self._emergency = True
        self.emergencies += 1
        e = brake_jerk(obs.a, self.shield.a_emergency, self.shield.j_emergency, dt)
        info["shield"] = "emergency"
        return Command(jerk=e, mode="emergency", solver_ok=cmd.solver_ok, fallback=cmd.fallback, info=info)
