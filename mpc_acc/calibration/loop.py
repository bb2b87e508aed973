"""A lean closed loop for calibration: a driver model behind a recorded leader, run after run.

It steps what :func:`~mpc_acc.closedloop.simulation.simulate` steps (the
sensor's gap ``(gap0 + x_l) - x``, the model's own acceleration law and delay
buffer, or the minjerk controller itself, and the plant's exact integration)
without what a calibration does not need (metrics, timings, per-step records of
modes and statuses, command objects of the acceleration models). The plant's
step is written out for the common case, with the plant's own arithmetic, and
left to :class:`~mpc_acc.closedloop.plant.Follower` whenever the vehicle may stop
inside the step; so the runs are identical to ``simulate()`` bit for bit
(tested), at about a third of its cost per step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_acc.calibration.models import ModelSpec
from mpc_acc.calibration.records import FloatArray, PairRecord
from mpc_acc.closedloop.plant import Follower, FollowerState
from mpc_acc.controllers import make_controller
from mpc_acc.controllers.base import Observation
from mpc_acc.controllers.drivers.delay import DelayBuffer
from mpc_acc.controllers.drivers.gm import GMParams, gm_accel
from mpc_acc.controllers.drivers.helly import HellyParams, helly_accel
from mpc_acc.controllers.drivers.idm import IDMParams, idm_accel

__all__ = ["Run", "initial_state", "run_model"]


@dataclass(frozen=True, eq=False)
class Run:
    """One closed-loop run over samples ``i0 .. i1`` of a record.

    Attributes
    ----------
    t : ndarray
        Times since ``i0`` [s].
    x, v, a, gap : ndarray
        The model follower's position [m], speed [m/s], acceleration [m/s^2] and gap [m]
        at every sample (after a collision: the gap 0, the speed and acceleration 0).
    collision : bool
        Whether the gap reached 0.
    """

    t: FloatArray
    x: FloatArray
    v: FloatArray
    a: FloatArray
    gap: FloatArray
    collision: bool


def initial_state(rec: PairRecord, i0: int) -> tuple[float, float, float]:
    """The recorded state at sample ``i0``: the smoothed speed (>= 0), the acceleration, the gap."""
    return max(float(rec.v_smooth[i0]), 0.0), float(rec.a[i0]), float(rec.gap[i0])


def _accel_law(spec: ModelSpec, theta: Any, dt: float) -> tuple[Callable[[float, float, float, float], float],
                                                                  DelayBuffer | None]:
    """The model's acceleration law ``f(v, a, v_l, gap)`` and its delay buffer, as its controller builds them."""
    opts = {**spec.fixed, **spec.params(theta)}
    if spec.name == "gm":
        gp = GMParams.from_mapping(opts, owner="gm")
        return (lambda v, a, vl, s: gm_accel(gp, v, vl, s)), DelayBuffer(gp.tau_d, dt)
    if spec.name == "helly":
        hp = HellyParams.from_mapping(opts, owner="helly")
        return (lambda v, a, vl, s: helly_accel(hp, v, a, vl, s)), DelayBuffer(hp.tau_d, dt)
    ip = IDMParams.from_mapping(opts, owner="idm")
    return (lambda v, a, vl, s: idm_accel(ip, v, vl, s)), None


def run_model(spec: ModelSpec, theta: Any, rec: PairRecord, i0: int = 0, i1: int | None = None) -> Run:
    """Run ``spec`` with parameters ``theta`` behind the recorded leader from the recorded state at ``i0``.

    Parameters
    ----------
    spec : ModelSpec
        The model.
    theta : sequence of float
        Its free parameters (:attr:`ModelSpec.names`).
    rec : PairRecord
        The record.
    i0, i1 : int, optional
        First and last sample (default: the whole record).

    Returns
    -------
    Run
        ``i1 - i0 + 1`` samples; the state at sample ``k`` is the one after ``k`` steps.
    """
    i1 = rec.n - 1 if i1 is None else i1
    n = i1 - i0 + 1
    dt = rec.dt
    v, a, gap0 = initial_state(rec, i0)
    x = 0.0
    xl = (rec.x_l[i0:i1 + 1] - rec.x_l[i0]).tolist()
    vl = rec.v_l[i0:i1 + 1].tolist()
    al = rec.a_l[i0:i1 + 1].tolist()
    xs, vs, as_, gs = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    plant = Follower(FollowerState(0.0, v, a))
    collision = False
    jerk_model = spec.name == "minjerk"
    if jerk_model:
        ctrl = make_controller("minjerk", spec.config(theta, dt))
        law: Callable[[float, float, float, float], float] | None = None
        delay = None
    else:
        law, delay = _accel_law(spec, theta, dt)
        if delay is not None:
            delay.reset(a)
    k = 0
    for k in range(n):
        gap = (gap0 + xl[k]) - x
        xs[k], vs[k], as_[k], gs[k] = x, v, a, gap
        if gap <= 0.0:
            collision = True
            break
        if k == n - 1:
            break
        if law is not None:
            now = law(v, a, vl[k], gap)
            u = delay.push(now) if delay is not None else now
            v1 = v + u * dt
            if v1 >= 0.0:  # the plant's step_accel without lag, no stop inside the step
                x, v, a = x + v * dt + u * dt * dt / 2.0, max(v1, 0.0), u
                continue
            plant.reset(FollowerState(x, v, a))
            st = plant.step_accel(float(u), dt)
        else:
            obs = Observation(t=k * dt, v=v, a=a, gap=gap, v_l=vl[k], a_l=al[k])
            if k == 0:
                ctrl.reset(obs)
            j = float(ctrl.step(obs).jerk or 0.0)  # minjerk always commands a finite jerk
            a1 = a + j * dt
            v1 = v + a * dt + j * dt * dt / 2.0
            if a * a1 >= 0.0 and v1 >= 0.0:  # step_jerk without lag: monotone speed that stays >= 0
                x, v, a = x + v * dt + a * dt * dt / 2.0 + j * dt**3 / 6.0, max(v1, 0.0), a1
                continue
            plant.reset(FollowerState(x, v, a))
            st = plant.step_jerk(j, dt)
        x, v, a = st.x, st.v, st.a
    if collision:
        for m in range(k + 1, n):
            xs[m], vs[m], as_[m], gs[m] = xs[k], 0.0, 0.0, 0.0
    t = np.arange(n, dtype=float) * dt
    return Run(t, np.array(xs), np.array(vs), np.array(as_), np.array(gs), collision)


