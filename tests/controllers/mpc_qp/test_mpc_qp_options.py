"""mpc-qp's typed options (controllers/mpc_qp/options.py): names, types, ranges, groups, effect."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mpc_acc.controllers import ControllerConfig, Observation, make_controller
from mpc_acc.controllers.mpc_qp import MpcQpController, MpcQpOptions
from mpc_acc.controllers.mpc_qp.options import OsqpSettings, Planning, RealTime, SolvePaths, Weights
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES

# The keys of the old untyped _DEFAULTS dict: every one must still be an option of that name.
OLD_KEYS = {
    "w_u", "w_gap", "w_v", "w_a", "terminal_gain", "terminal_gain_reg", "w_cruise_v", "w_cruise_a", "slack_lin",
    "slack_quad", "t_arrival_max", "reengage_dv", "hold_steps", "time_gap_margin", "slope_speed_step",
    "leader_accel_time", "eps", "eps_retry", "osqp_scaling", "max_iter", "polish", "uniform_stages", "rho",
    "sigma", "alpha", "adaptive_rho", "adaptive_rho_interval", "check_termination", "polish_refine_iter",
    "kkt_cache", "banded", "banded_iter", "fast_path", "parametric", "regulate_inside",
}
# Added since: the soft banded path (issue 12), the step's time budget and the interior point's cap, the
# steady lane.
NEW_KEYS = {"banded_soft", "steady_lane", "step_budget", "ipm_max_iter", "ipm_polish", "ipm_backup", "ipm_compiled",
            "ipm_riccati", "prepare", "prepare_maps", "ipm_certify", "ipm_warm_centre",
            "miss_accel", "miss_gap"}
BOOLS = {"prepare", "prepare_maps", "ipm_certify", "ipm_warm_centre", "ipm_polish", "ipm_backup", "ipm_compiled",
         "ipm_riccati", "polish", "uniform_stages", "adaptive_rho", "kkt_cache", "banded", "fast_path", "parametric",
         "regulate_inside", "banded_soft", "steady_lane"}
INTS = {"hold_steps", "osqp_scaling", "max_iter", "adaptive_rho_interval", "check_termination",
        "polish_refine_iter", "banded_iter", "ipm_max_iter"}


def _cfg(**options):
    return ControllerConfig(limits=PROFILES["jis-d0801"], detection_range=1000.0, horizon=20, options=options)


def test_every_old_key_is_an_option_with_its_type():
    types = MpcQpOptions.field_types()
    assert set(types) == OLD_KEYS | NEW_KEYS
    for name, kind in types.items():
        want = bool if name in BOOLS else int if name in INTS else float
        assert kind is want, (name, kind)
    assert MpcQpController.Options is MpcQpOptions


def test_every_option_is_documented():
    for name, _kind, _default, allowed, doc in MpcQpOptions.describe():
        assert doc and allowed, name


def test_groups_partition_the_options():
    groups = (Weights, Planning, SolvePaths, RealTime, OsqpSettings)
    names = [f.name for g in groups for f in dataclasses.fields(g)]
    assert sorted(names) == sorted(OLD_KEYS | NEW_KEYS) and len(names) == len(set(names))
    o = MpcQpOptions.from_mapping({"w_u": 3.0, "eps": 1e-4, "banded": False, "hold_steps": 2}, owner="mpc-qp")
    assert o.weights.w_u == 3.0 and o.osqp.eps == 1e-4 and o.solve_paths.banded is False
    assert o.planning.hold_steps == 2 and o.weights == Weights(w_u=3.0)


@pytest.mark.parametrize(("key", "value"), [
    ("no_such", 1.0),  # unknown
    ("banded", 0.5),  # a bool is true or false (or 0/1)
    ("banded", "yes"),
    ("max_iter", 1.5),  # an int is integral
    ("max_iter", 0),
    ("hold_steps", -1),
    ("w_u", 0.0),  # the jerk cost must stay: the closed form divides by w_u
    ("w_gap", -1.0),
    ("eps", 0.0),
    ("alpha", 2.0),  # OSQP's relaxation lies in (0, 2)
    ("rho", float("nan")),
    ("terminal_gain", float("inf")),
])
def test_bad_option_refused_in_one_line(key, value):
    with pytest.raises(ParameterError) as info:
        MpcQpController(_cfg(**{key: value}))
    msg = str(info.value)
    assert "\n" not in msg and f"controller.options.{key}" in msg and "mpc-qp" in msg


def test_values_are_converted_to_the_field_type():
    o = MpcQpOptions.from_mapping({"banded": 0.0, "fast_path": 1, "max_iter": 100.0, "w_u": 2}, owner="mpc-qp")
    assert o.banded is False and o.fast_path is True
    assert o.max_iter == 100 and type(o.max_iter) is int
    assert o.w_u == 2.0 and type(o.w_u) is float  # floats stay floats (bit-identical arithmetic)


def test_shield_key_is_left_to_make_controller_and_foreign_keys_refused():
    # The safety shield's switch shares config.options (make_controller reads it); another
    # controller's parameters do not belong there and are refused.
    ctrl = MpcQpController(_cfg(shield=False))
    assert ctrl.options == MpcQpOptions()
    with pytest.raises(ParameterError, match=r"controller\.options\.gm"):
        MpcQpController(_cfg(gm=None))


def test_w_u_changes_the_plan():
    # Regulation 1 m behind the target headway (t_rem = 0: the stage weights and w_u set the
    # balance; an approach's terminal gain of 1e4 makes its plan the quintic whatever w_u is;
    # 5 m would saturate the jerk limit either way).
    cfg = _cfg()
    obs = Observation(0.0, 15.0, 0.0, cfg.headway(15.0, 15.0) + 1.0, 15.0, 0.0)
    base = MpcQpController(cfg).plan(obs, t_rem=0.0)
    ctrl = MpcQpController(_cfg(w_u=2))
    assert ctrl.options.w_u == 2.0
    heavy = ctrl.plan(obs, t_rem=0.0)
    assert base.ok and heavy.ok
    # A costlier jerk, a gentler plan: measured max |jerk| 2.29 -> 1.61 m/s^3 (limit 2.5), the
    # jerk cost sum u^2 h 1.89 -> 0.90.
    assert np.max(np.abs(heavy.jerk)) < 0.8 * np.max(np.abs(base.jerk)) < 0.8 * 2.5
    assert np.sum(heavy.jerk**2 * heavy.h) < 0.6 * np.sum(base.jerk**2 * base.h)


def test_options_through_make_controller():
    shielded = make_controller("mpc-qp", _cfg(w_u=2.0))
    assert shielded.inner.options.w_u == 2.0
    with pytest.raises(ParameterError, match="banded"):
        make_controller("mpc-qp", _cfg(banded=0.5))


def test_options_instance_is_taken_as_it_is():
    opts = MpcQpOptions(w_u=4.0)
    assert MpcQpOptions.from_mapping(opts, owner="mpc-qp") is opts
    assert MpcQpOptions().to_dict()["max_iter"] == 20000
