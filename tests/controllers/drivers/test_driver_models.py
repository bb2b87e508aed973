"""Car-following models against analytic properties of their own, and the reproduction."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mpc_acc.cli import main
from mpc_acc.closedloop.leaders import ConstantSpeedLeader
from mpc_acc.closedloop.scenario import Scenario
from mpc_acc.closedloop.simulation import simulate
from mpc_acc.controllers import ControllerConfig, Observation, make_controller
from mpc_acc.controllers.drivers.delay import DelayBuffer
from mpc_acc.controllers.drivers.gm import GMController, GMParams
from mpc_acc.controllers.drivers.helly import HellyParams
from mpc_acc.controllers.drivers.idm import IDMParams, idm_accel, idm_equilibrium_gap
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES
from mpc_acc.tools.reproduce import (
    SIMULATOR,
    gm_final_gap_no_delay,
    infer_simulator_speed,
    reproduce,
    run_gm,
)


def _run(name, v0, gap0, v_l, duration, dt=0.05, params=None):
    cfg = ControllerConfig(dt=dt, limits=PROFILES["none"], options=params.to_dict() if params else {})
    sc = Scenario(name="t", v0=v0, a0=0.0, gap0=gap0, leader=ConstantSpeedLeader(v_l), duration=duration, dt=dt,
                  limits=PROFILES["none"], controller=name, config=cfg)
    return simulate(sc, make_controller(name, cfg))


def test_delay_buffer_exact_and_interpolated():
    b = DelayBuffer(0.3, 0.1)
    b.reset(-1.0)
    out = [b.push(float(k)) for k in range(6)]
    assert out == [-1.0, -1.0, -1.0, 0.0, 1.0, 2.0]
    b = DelayBuffer(0.25, 0.1)  # not a multiple: linear interpolation, exact on a ramp
    b.reset(0.0)
    out = [b.push(float(k)) for k in range(8)]
    assert out[5] == pytest.approx(5 - 2.5)
    with pytest.raises(ParameterError):
        DelayBuffer(-0.1, 0.1)


def test_gm_invariant_gives_final_gap():
    """Without delay, ln v + c s^(1-l)/(l-1) is conserved; the simulation converges to it at O(dt)."""
    p = GMParams(tau_d=0.0)
    exact = gm_final_gap_no_delay(p, 17.3, 47.141, 7.5)
    errs = []
    for dt in (0.02, 0.01):
        r = run_gm(p, 17.3, 0.0, dt=dt, duration=80.0)
        errs.append(abs(r.metrics["final_gap"] - exact))
    assert errs[1] < errs[0] and errs[1] < 0.03
    assert 1.7 < errs[0] / errs[1] < 2.3  # first order in dt


def test_gm_delay_is_a_pure_shift():
    """With tau_d a multiple of dt the first reaction comes exactly tau_d late."""
    cfg = ControllerConfig(dt=0.05, options=GMParams(tau_d=0.25).to_dict())
    ctrl = GMController(cfg)
    obs = Observation(t=0, v=20.0, a=-0.3, gap=40.0, v_l=10.0, a_l=0.0)
    ctrl.reset(obs)
    cmds = [ctrl.step(obs).accel for _ in range(7)]
    expect = 0.9 * 20.0 * (10.0 - 20.0) / 40.0**1.1
    assert cmds[:5] == [-0.3] * 5 and cmds[5] == pytest.approx(expect)


def test_helly_steady_state_gap():
    """Steady state of Eq. 2: zero relative speed and gap = D = alpha + beta v."""
    p = HellyParams(c1=0.5, c2=0.125, alpha=6.0, beta=1.0, tau_d=0.0)
    r = _run("helly", 10.0, 30.0, 10.0, 120.0, params=p)
    assert r.metrics["final_gap"] == pytest.approx(6.0 + 1.0 * 10.0, abs=1e-3)
    assert abs(r.metrics["final_rel_speed"]) < 1e-4


def test_idm_equilibrium_and_free_road():
    p = IDMParams(v0=30.0)
    for v in (5.0, 10.0, 20.0):
        s = idm_equilibrium_gap(p, v)
        assert idm_accel(p, v, v, s) == pytest.approx(0.0, abs=1e-12)
    r = _run("idm", 10.0, 40.0, 10.0, 200.0, params=p)
    assert r.metrics["final_gap"] == pytest.approx(idm_equilibrium_gap(p, 10.0), abs=1e-3)
    assert idm_accel(p, 0.0, 0.0, math.inf) == pytest.approx(p.a_max)
    assert idm_accel(p, p.v0, 0.0, math.inf) == pytest.approx(0.0)


@pytest.mark.parametrize("bad", [lambda: GMParams(tau_d=-1.0), lambda: GMParams(l=5.0), lambda: GMParams(m=-1),
                                 lambda: GMParams(c=0.0), lambda: IDMParams(T=0.0), lambda: IDMParams(b=-1),
                                 lambda: HellyParams(tau_d=-0.1), lambda: HellyParams(c1=float("nan"))])
def test_bad_model_parameters_raise(bad):
    with pytest.raises(ParameterError):
        bad()


def test_inferred_simulator_speed_is_consistent():
    v0, a0 = infer_simulator_speed()
    c = SIMULATOR
    # Coasting at a0 from 20 m/s must close exactly 150 - 47.141 m in 9.225 s.
    closed = (c.v_start - c.v_l) * c.t_brake + 0.5 * a0 * c.t_brake**2
    assert closed == pytest.approx(c.gap_start - c.gap_brake, abs=1e-9)
    assert v0 == pytest.approx(c.v_start + a0 * c.t_brake)
    assert 17.0 < v0 < 17.6


def test_reproduce_writes_everything(tmp_path, capsys):
    rc = main(["reproduce", "--out", str(tmp_path), "--dt", "0.02"])
    assert rc == 0
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(pngs) == 6
    assert (tmp_path / "reproduction.md").read_text().startswith("# Reproduction")
    rows = (tmp_path / "reproduction.csv").read_text().splitlines()
    assert rows[0].startswith("curve,") and len(rows) == 8


def test_reproduction_rows_agree_with_paper(tmp_path):
    rep = reproduce(tmp_path, dt=0.02)
    rows = rep["rows"]
    mono = {r["p"]: r["monotone_speed"] for r in rows[:4]}
    assert mono == {1.5: False, 1.667: True, 2.367: True, 3.0: False}
    assert all(r["final_headway_m"] == pytest.approx(16.0, abs=1e-9) for r in rows[:4])
    by_p = {r["p"]: r for r in rows[:4]}
    assert by_p[1.5]["max_accel_mps2"] > 0  # accelerates before it decelerates
    assert by_p[3.0]["max_accel_mps2"] > 0
    assert by_p[2.367]["peak_decel_mps2"] > by_p[1.667]["peak_decel_mps2"]  # smaller peak
    gm = rows[5]
    mj = rows[4]
    # GM ends about a car length (4-6 m) further back than the minimum-jerk model.
    assert 4.0 < gm["final_headway_m"] - mj["final_headway_m"] < 6.5
    v_fit = rep["notes"]["gm_v0_for_paper_gap_no_delay_mps"]
    assert gm_final_gap_no_delay(replace(GMParams(), tau_d=0.0), v_fit, 47.141, 7.5) == pytest.approx(12.899, abs=1e-6)


@pytest.mark.parametrize(("controller", "override", "needle"), [
    ("gm", "gm.tau_d=-0.5", "tau_d"), ("gm", "gm.l=4", "gm.l = 4"), ("gm", "gm.m=-1", "gm.m = -1"),
    ("idm", "idm.T=0", "idm.T = 0"), ("idm", "idm.T=-1", "idm.T = -1"),
    ("helly", "helly.tau_d=-1", "helly.tau_d = -1"), ("gm", "gm.c=abc", "gm.c"),
])
def test_bad_model_parameters_exit_2(problems_dir, capsys, controller, override, needle):
    rc = main(["simulate", str(problems_dir / "closed_loop_approach.toml"), "--controller", controller,
               "--set", override, "--json"])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1


def test_model_parameters_reach_the_model(problems_dir):
    from mpc_acc.closedloop.scenario import load_scenario

    sc = load_scenario(problems_dir / "closed_loop_approach.toml", ["idm.T=2.0", "gm.c=0.5"])
    assert sc.config_for("idm").options["T"] == 2.0 and sc.config_for("gm").options["c"] == 0.5
    assert sc.config_for("gm").options["tau_d"] == sc.config.tau_d  # the driver's reaction time by default
    assert make_controller("idm", sc.config_for("idm")).params.T == 2.0
