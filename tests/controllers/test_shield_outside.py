"""The shield outside the envelope: no collision that braking from the first observation avoids.

Oracle: the leader brakes at ``D`` (4-10 m/s^2, beyond the envelope's 3) from
t = 0 to a stop; the follower brakes from t = 0 with the emergency actuator the
shield itself has (``a_emergency = -9 m/s^2`` reached at ``j_emergency =
30 m/s^3``), integrated on a 1 ms grid, independently of the shield's
certificate. Wherever that keeps a positive gap, the shielded MPC must not
collide (issue 13, S2: against ``D_l = 3`` alone the certificate passed while a
10 m/s^2 leader closed a 2 m gap, and both MPCs followed into a collision).
Braking at -9 m/s^2 *instantly* is not realisable by a jerk-driven plant and is
not the oracle.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mpc_acc.closedloop.leaders import PiecewiseAccelLeader
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, make_controller
from mpc_acc.controllers.safety import ShieldConfig
from mpc_acc.limits import get_profile

JIS = get_profile("jis-d0801")
EMERGENCY = ShieldConfig()


def oracle_min_gap(v_l: float, D: float, v0: float, gap0: float, h: float = 1e-3, T: float = 20.0) -> float:
    """Least gap when both brake from t = 0: the leader at ``D``, the follower with the emergency actuator."""
    t = np.arange(0.0, T, h)
    A, J = EMERGENCY.a_emergency, EMERGENCY.j_emergency
    a = np.maximum(-J * t, A)
    v = v0 + np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * h)])
    v = np.maximum(v, 0.0)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * h)])
    tl = np.minimum(t, v_l / D)
    x_l = gap0 + v_l * tl - 0.5 * D * tl * tl
    return float((x_l - x).min())


def run(name: str, v_l: float, D: float, v0: float, gap0: float, duration: float = 10.0):
    cfg = ControllerConfig(dt=0.1, limits=JIS)
    sc = Scenario(name="outside", v0=v0, a0=0.0, gap0=gap0, leader=PiecewiseAccelLeader(v_l, (0.0,), (-D,)),
                  duration=duration, dt=0.1, limits=JIS, controller=name, config=cfg)
    return simulate(sc, make_controller(name, cfg))


@pytest.mark.parametrize("name", ["mpc-qp", "mpc-nlp"])
def test_the_issue_case_brakes_at_once(name):
    # Leader 29 m/s braking at 10 m/s^2 from t = 0, follower 22 m/s 2 m behind: both MPCs
    # followed normally for 4-6 steps and collided at 2.6-2.8 s.
    assert oracle_min_gap(29.0, 10.0, 22.0, 2.0) > 1.0
    r = run(name, 29.0, 10.0, 22.0, 2.0, duration=4.0)
    assert r.metrics["collisions"] == 0
    assert r.modes[0] == "emergency"


GRID = [(D, v_l, v_l + dv, gap) for D, v_l, dv, gap in
        itertools.product((4.0, 6.0, 10.0), (10.0, 30.0), (0.0, 10.0), (2.0, 10.0, 40.0))]


def test_no_collision_the_emergency_actuator_avoids():
    avoidable = unavoidable = emergencies = 0
    for D, v_l, v0, gap in GRID:
        margin = oracle_min_gap(v_l, D, v0, gap)
        r = run("mpc-qp", v_l, D, v0, gap)
        collided = r.metrics["collisions"] > 0
        emergencies += "emergency" in r.modes
        if margin > 0.0:
            avoidable += 1
            assert not collided, (D, v_l, v0, gap, margin, r.metrics["min_gap"])
        else:
            unavoidable += 1
            assert collided, (D, v_l, v0, gap, margin)  # the oracle is the best the actuator can do
    # The grid has both kinds, and the shield had to act beyond the comfort limits in some.
    assert avoidable >= 20 and unavoidable >= 1 and emergencies >= 5
