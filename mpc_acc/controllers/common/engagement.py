"""When an approach engages: the planned arrival ``t + p L / dv`` and the rule that sets it.

An approach exists while the follower closes in (``dv = v - v_l > 0``) from
outside the target headway (``L = gap - S(v_l, v_l) > 0``); its arrival is
planned ``p L / dv`` ahead (:func:`~mpc_acc.controllers.common.horizon.reaching_time`).
With a *fixed* arrival (``config.arrival == "fixed"``) it is set at engagement
and the remaining time shrinks; with ``replan`` it is recomputed every step::

    eng = Engagement(p=2.367, t_max=60.0, engage_dv=0.5)
    t_rem = eng.update(obs.t, obs.v - obs.v_l, obs.gap - S_eq)   # 0: no approach (regulate)
    eng.t_arrival                                                 # planned arrival [s] or None
    eng.peek(t1, dv1, L1)                                         # update's answer, nothing changed
    eng.reset()                                                   # no leader: forget it

The laws differ in the details, each an explicit parameter (their results are
unchanged by the move to one rule):

mpc-qp
    ``engage_dv = reengage_dv`` (0.5 m/s), ``t_max = t_arrival_max`` (60 s),
    ``replan_dv = 0``, ``remaining = "arrival"``. It still codes this rule in its
    own step; this call reproduces it.
mpc-nlp
    ``engage_dv = replan_dv = engage_dv`` (0.5 m/s), ``t_max = t_arrival_max``
    (60 s), ``drop_inside``.
minjerk no longer uses this rule: it re-engages on any departure from its plan
(:mod:`~mpc_acc.controllers.drivers.minjerk`). ``after_arrival = False`` was its setting.
"""

from __future__ import annotations

import math
from typing import Literal

from mpc_acc.controllers.common.horizon import reaching_time

__all__ = ["Engagement"]

Remaining = Literal["arrival", "reach"]


class Engagement:
    """The planned arrival of the current approach and the (re)engagement rule.

    Parameters
    ----------
    p : float
        Reaching-time factor of ``p L / dv`` [-].
    t_max : float, optional
        Cap on the reaching time [s] (mpc-qp and mpc-nlp: ``t_arrival_max``).
    engage_dv : float, optional
        Fixed arrival: the closing speed ``dv`` must exceed this for an approach
        to engage, first or after an arrival [m/s]. Engaging on any ``dv > 0``
        starts 60 s approaches on numerical noise in steady following.
    replan : bool, optional
        Recompute the arrival every step (``config.arrival == "replan"``).
    replan_dv : float, optional
        The same threshold when replanning [m/s] (mpc-qp: 0, mpc-nlp: ``engage_dv``).
    drop_inside : bool, optional
        Fixed arrival: drop a pending arrival as soon as the follower is inside
        the target headway (``L <= 0``): it was planned for a leader that has
        since braked or been replaced by a cut-in (mpc-nlp).
    after_arrival : bool, optional
        Fixed arrival: once it has passed a new approach may engage (False:
        regulate until the law drops its arrival).
    remaining : {"arrival", "reach"}, optional
        Replanning: the remaining time is ``t_arrival - t`` (mpc-qp; one
        rounding more) or the reaching time itself (mpc-nlp).

    Attributes
    ----------
    t_arrival : float or None
        The planned arrival time [s]; None without an approach. Writable (a law
        may drop it for reasons of its own).

    Notes
    -----
    An infinite reaching time (``p L / dv`` overflowing with ``t_max = inf``,
    which needs a gap of ~1e298 m) engages nothing.
    """

    __slots__ = ("after_arrival", "drop_inside", "engage_dv", "p", "remaining", "replan", "replan_dv", "t_arrival",
                 "t_max")

    def __init__(self, p: float, t_max: float = math.inf, engage_dv: float = 0.0, *, replan: bool = False,
                 replan_dv: float = 0.0, drop_inside: bool = False, after_arrival: bool = True,
                 remaining: Remaining = "reach") -> None:
        self.p = p
        self.t_max = t_max
        self.engage_dv = engage_dv
        self.replan = replan
        self.replan_dv = replan_dv
        self.drop_inside = drop_inside
        self.after_arrival = after_arrival
        self.remaining = remaining
        self.t_arrival: float | None = None

    def reset(self) -> None:
        """Forget the approach (no leader, or a new run)."""
        self.t_arrival = None

    def time_left(self, t: float) -> float:
        """``max(0, t_arrival - t)`` [s], 0 without an approach (no update)."""
        t_arr = self.t_arrival
        return max(0.0, t_arr - t) if t_arr is not None else 0.0

    def peek(self, t: float, dv: float, L: float) -> float:
        """What :meth:`update` would return at ``t``, leaving the arrival as it is."""
        kept = self.t_arrival
        try:
            return self.update(t, dv, L)
        finally:
            self.t_arrival = kept

    def update(self, t: float, dv: float, L: float) -> float:
        """Apply the rule at time ``t`` and return the remaining time to the arrival [s].

        Parameters
        ----------
        t : float
            Time now [s].
        dv : float
            Closing speed ``v - v_l`` [m/s].
        L : float
            Excess gap ``gap - S(v_l, v_l)`` [m].

        Returns
        -------
        float
            The remaining time [s]; 0 without an approach (the law regulates).
        """
        if self.replan:
            tr = reaching_time(dv, L, self.p, self.t_max) if dv > self.replan_dv else 0.0
            if 0.0 < tr < math.inf:
                t_new = self.t_arrival = t + tr
                return max(0.0, t_new - t) if self.remaining == "arrival" else tr
            self.t_arrival = None
            return 0.0
        t_arr: float | None = self.t_arrival
        if t_arr is not None and self.drop_inside and L <= 0.0 and t < t_arr:
            t_arr = None
        if (t_arr is None or (self.after_arrival and t >= t_arr)) and dv > self.engage_dv:
            tr = reaching_time(dv, L, self.p, self.t_max)
            if 0.0 < tr < math.inf:
                t_arr = t + tr
        self.t_arrival = t_arr
        return max(0.0, t_arr - t) if t_arr is not None else 0.0
