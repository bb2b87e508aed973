"""Tests of leader profiles and trace loading against analytic oracles."""

from __future__ import annotations

import csv
import dataclasses
import math
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpc_acc.closedloop.leaders import (
    BrakingLeader,
    ConstantSpeedLeader,
    CutInLeader,
    Leader,
    SineLeader,
    StopAndGoLeader,
    Trace,
    TraceLeader,
    load_trace,
    trace_names,
)
from mpc_acc.closedloop.leaders.traces import rate_limit
from mpc_acc.errors import InputError, ProblemError

DATA = files("mpc_acc.data").joinpath("drive_cycles")


def _fine_integral(leader: Leader, t_end: float, n: int = 20001) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative trapezoid of the leader's speed on a fine grid."""
    t = np.linspace(0.0, t_end, n)
    _, v, _ = leader.states(t)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return t, x


PROFILES = [
    ConstantSpeedLeader(20.0),
    ConstantSpeedLeader(15.0, accel=-2.5),
    ConstantSpeedLeader(5.0, accel=0.8),
    BrakingLeader(25.0, start=5.0, decel=6.0),
    BrakingLeader(25.0, start=3.0, decel=2.0, final_speed=10.0),
    StopAndGoLeader(12.0),
    StopAndGoLeader(8.0, cruise=3.0, decel=4.0, dwell=2.0, accel=2.0, cycles=2),
    SineLeader(15.0, amplitude=15.0, period=7.0),
    CutInLeader(20.0, time=6.0, gap=15.0, new_speed=12.0, accel=-1.0),
]


# ---------------------------------------------------------------- profiles


def test_braking_closed_form():
    v, start, d, vf = 30.0, 4.0, 5.0, 5.0
    lead = BrakingLeader(v, start=start, decel=d, final_speed=vf)
    tb_total = (v - vf) / d
    for t in np.linspace(0.0, 20.0, 401):
        tb = min(max(t - start, 0.0), tb_total)
        x_ref = v * t - d * tb**2 / 2 - (v - vf) * max(0.0, t - start - tb_total)
        v_ref = v - d * tb
        x, vv, a = lead.state(float(t))
        assert x == pytest.approx(x_ref, abs=1e-9)
        assert vv == pytest.approx(v_ref, abs=1e-12)
        inside = start <= t < start + tb_total
        assert a == (-d if inside else 0.0)
    assert lead.stop_time == pytest.approx(start + tb_total)


def test_braking_to_full_stop_distance():
    lead = BrakingLeader(20.0, start=2.0, decel=4.0)
    x, v, a = lead.state(100.0)
    assert (x, v, a) == (pytest.approx(20.0 * 2.0 + 20.0**2 / 8.0), 0.0, 0.0)


def test_constant_decel_stops_and_stays():
    lead = ConstantSpeedLeader(15.0, accel=-3.0)
    assert lead.state(5.0) == (pytest.approx(15.0**2 / 6.0), 0.0, 0.0)
    assert lead.state(50.0) == (pytest.approx(15.0**2 / 6.0), 0.0, 0.0)
    x, v, a = lead.state(2.0)
    assert (x, v, a) == (pytest.approx(30.0 - 6.0), pytest.approx(9.0), -3.0)


def test_sine_closed_form():
    V, A, P = 10.0, 4.0, 8.0
    lead = SineLeader(V, A, P)
    w = 2 * math.pi / P
    for t in (0.0, 1.0, 2.0, 5.5, 17.3):
        _, v, a = lead.state(t)
        assert v == pytest.approx(V + A * math.sin(w * t))
        assert a == pytest.approx(A * w * math.cos(w * t))
    # over a whole period the sine term integrates to zero
    assert lead.state(3 * P)[0] == pytest.approx(V * 3 * P)


def test_stop_and_go_cycle_oracle():
    v, cruise, d, dwell, acc = 10.0, 4.0, 2.5, 3.0, 2.0
    lead = StopAndGoLeader(v, cruise=cruise, decel=d, dwell=dwell, accel=acc)
    period = cruise + v / d + dwell + v / acc
    dist = v * cruise + v**2 / (2 * d) + v**2 / (2 * acc)
    assert lead.period == pytest.approx(period)
    for n in range(4):
        x, vv, a = lead.state(n * period)
        assert x == pytest.approx(n * dist)
        assert vv == pytest.approx(v)
        # in the middle of the dwell the leader stands still
        t_dwell = n * period + cruise + v / d + dwell / 2
        x, vv, a = lead.state(t_dwell)
        assert (vv, a) == (0.0, 0.0)
        assert x == pytest.approx(n * dist + v * cruise + v**2 / (2 * d))


def test_stop_and_go_finite_cycles_then_cruises():
    lead = StopAndGoLeader(8.0, cycles=2)
    p = lead.period
    x_end = lead.state(2 * p)[0]
    x, v, a = lead.state(2 * p + 10.0)
    assert (x, v, a) == (pytest.approx(x_end + 80.0), 8.0, 0.0)


def test_cut_in_state_and_window():
    lead = CutInLeader(20.0, time=5.0, gap=12.0, new_speed=10.0, accel=-2.0)
    assert lead.state(4.0) == (80.0, 20.0, 0.0)
    x, v, a = lead.state(7.0)  # 2 s after the cut-in
    assert (x, v, a) == (pytest.approx(100.0 + 20.0 - 4.0), pytest.approx(6.0), -2.0)
    assert lead.state(100.0)[1:] == (0.0, 0.0)  # the new vehicle stopped
    assert lead.cut_in_time == 5.0 and lead.cut_in_gap == 12.0
    assert lead.cut_in(4.9, 5.0) == 12.0
    assert lead.cut_in(5.0, 5.1) is None
    assert lead.cut_in(0.0, 4.9) is None


@pytest.mark.parametrize("lead", PROFILES, ids=lambda p: type(p).__name__)
def test_position_is_integral_of_speed(lead):
    t = np.linspace(0.0, 60.0, 20001)
    x, v, _ = lead.states(t)
    assert np.all(v >= 0.0)
    assert x[0] == 0.0
    # cell by cell, the position increment is the trapezoid of the speed
    # (exact for constant acceleration, O(da dt^2) at a kink); a cell holding a
    # speed jump (the cut-in) is excluded
    dt = np.diff(t)
    trap = 0.5 * (v[1:] + v[:-1]) * dt
    smooth = np.abs(np.diff(v)) < 0.5
    assert smooth.sum() >= len(smooth) - 1
    assert np.max(np.abs(np.diff(x) - trap)[smooth]) < 2e-5  # kink: da dt^2 / 8
    if smooth.all():
        _, x_ref = _fine_integral(lead, 60.0)
        assert np.max(np.abs(x - x_ref)) < 1e-3


@pytest.mark.parametrize("lead", PROFILES, ids=lambda p: type(p).__name__)
def test_accel_is_derivative_of_speed(lead):
    t = np.linspace(0.0, 60.0, 6001)
    _, v, a = lead.states(t)
    dv = np.diff(v) / np.diff(t)
    mid = 0.5 * (a[1:] + a[:-1])
    # away from the few jumps of a, the slope matches the mean acceleration
    good = np.abs(np.diff(a)) < 0.5
    assert good.mean() > 0.9
    assert np.allclose(dv[good], mid[good], atol=1e-3)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    v=st.floats(0.0, 40.0),
    start=st.floats(0.0, 10.0),
    d=st.floats(0.1, 15.0),
    frac=st.floats(0.0, 1.0),
    t=st.floats(-5.0, 100.0),
)
def test_braking_speed_never_negative(v, start, d, frac, t):
    lead = BrakingLeader(v, start=start, decel=d, final_speed=v * frac)
    _, vv, _ = lead.state(t)
    assert vv >= 0.0
    assert vv >= v * frac - 1e-9 or t < 0


@settings(derandomize=True, max_examples=60, deadline=None)
@given(
    v=st.floats(0.1, 40.0),
    cruise=st.floats(0.0, 20.0),
    d=st.floats(0.1, 15.0),
    dwell=st.floats(0.0, 10.0),
    acc=st.floats(0.1, 10.0),
    t=st.floats(0.0, 500.0),
)
def test_stop_and_go_speed_bounds(v, cruise, d, dwell, acc, t):
    lead = StopAndGoLeader(v, cruise=cruise, decel=d, dwell=dwell, accel=acc)
    _, vv, _ = lead.state(t)
    assert 0.0 <= vv <= v + 1e-9


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: BrakingLeader(20.0, start=1.0, decel=0.0), "leader.decel"),
        (lambda: BrakingLeader(20.0, start=1.0, decel=16.0), "leader.decel"),
        (lambda: BrakingLeader(20.0, start=1.0, decel=3.0, final_speed=25.0), "leader.final_speed"),
        (lambda: BrakingLeader(20.0, start=-1.0, decel=3.0), "leader.start"),
        (lambda: BrakingLeader(-1.0, start=1.0, decel=3.0), "leader.speed"),
        (lambda: ConstantSpeedLeader(math.nan), "leader.speed"),
        (lambda: SineLeader(5.0, amplitude=6.0, period=10.0), "leader.amplitude"),
        (lambda: SineLeader(5.0, amplitude=1.0, period=0.0), "leader.period"),
        (lambda: StopAndGoLeader(0.0), "leader.speed"),
        (lambda: StopAndGoLeader(10.0, dwell=-1.0), "leader.dwell"),
        (lambda: StopAndGoLeader(10.0, cycles=0), "leader.cycles"),
        (lambda: CutInLeader(20.0, time=5.0, gap=0.0, new_speed=10.0), "leader.gap"),
        (lambda: CutInLeader(20.0, time=5.0, gap=10.0, new_speed=-1.0), "leader.new_speed"),
        (lambda: BrakingLeader("20", start=1.0, decel=3.0), "leader.speed"),
    ],
)
def test_bad_parameters(make, field):
    with pytest.raises(ProblemError) as exc:
        make()
    assert exc.value.field == field
    assert field in str(exc.value)


def test_leaders_are_frozen():
    lead = BrakingLeader(20.0, start=1.0, decel=3.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        lead.decel = 4.0  # type: ignore[misc]
    assert lead.name == "braking"


# ---------------------------------------------------------------- shipped traces


def _raw_last_time(fname: str, col: int) -> float:
    with DATA.joinpath(fname).open(encoding="utf-8-sig", newline="") as fh:
        rows = list(csv.reader(fh))
    return float(rows[-1][col])


@pytest.mark.parametrize(
    ("name", "fname", "col"),
    [
        ("udds", "udds.csv", 0),
        ("hwfet", "hwfet.csv", 0),
        ("us06", "us06.csv", 0),
        ("wltc_3b", "wltc_3b.csv", 0),
        ("tsdc_trip_42648", "tsdc_trip_42648.csv", 0),
        ("cmap_4115766_1_2007-03-28", "cmap_4115766_1_2007-03-28.csv", 1),
    ],
)
def test_shipped_traces_load(name, fname, col):
    tr = load_trace(name, 0.1)
    assert name in trace_names()
    assert tr.duration == pytest.approx(_raw_last_time(fname, col))
    assert np.allclose(np.diff(tr.t), 0.1)
    assert tr.t[0] == 0.0
    assert np.all(tr.v >= 0.0)
    assert np.all(tr.accel <= 4.0) and np.all(tr.accel >= -9.0)


@pytest.mark.parametrize(
    ("name", "duration_s", "max_kmh", "km"),
    [
        ("udds", 1369.0, 91.2, 12.0),
        ("hwfet", 765.0, None, 16.5),
        ("us06", 600.0, 129.0, None),
        ("wltc", 1800.0, None, 23.3),
    ],
)
def test_shipped_traces_match_readme(name, duration_s, max_kmh, km):
    tr = load_trace(name, 0.1)
    assert tr.duration == duration_s
    assert len(tr.t) == round(duration_s / 0.1) + 1
    if max_kmh is not None:
        assert abs(tr.v.max() * 3.6 - max_kmh) < 0.5
    if km is not None:
        assert abs(tr.distance / 1000.0 - km) < 0.1
    assert tr.repairs == ()


def test_us06_accel_matches_readme():
    acc = load_trace("us06", 1.0).accel
    assert acc.max() == pytest.approx(3.8, abs=0.1)
    assert acc.min() == pytest.approx(-3.1, abs=0.1)


def test_aliases():
    assert np.array_equal(load_trace("wltc", 1.0).v, load_trace("wltc_3b", 1.0).v)
    assert load_trace("real_trip_tsdc", 1.0).name == "tsdc_trip_42648"
    assert load_trace("cmap", 1.0).name == load_trace("real_trip", 1.0).name


def test_cmap_reports_gaps_and_is_bounded():
    tr = load_trace("real_trip", 0.1)
    assert tr.fmt == "cmap"
    assert any("gap" in r for r in tr.repairs)
    assert np.all(np.abs(np.diff(tr.v)) / 0.1 <= 9.0)
    assert np.all(np.diff(tr.v) / 0.1 <= 4.0)
    # mph to m/s: the README's max speed is stored in mph
    with DATA.joinpath("cmap_4115766_1_2007-03-28.csv").open(newline="") as fh:
        mph = max(float(r["speed_mph"]) for r in csv.DictReader(fh))
    assert tr.v.max() == pytest.approx(mph * 0.44704, rel=1e-9)


def test_trace_leader_kinematics():
    tr = load_trace("us06", 0.5)
    lead = TraceLeader(tr)
    assert lead.name == "us06"
    # at samples the speed is the trace speed
    _, v, a = lead.states(tr.t[:-1])
    assert np.allclose(v, tr.v[:-1])
    assert np.allclose(a, tr.accel)
    # position is the integral of the piecewise-linear speed
    t, x_ref = _fine_integral(lead, 120.0, n=24001)
    x, _, _ = lead.states(t)
    assert np.max(np.abs(x - x_ref)) < 1e-3
    assert lead.state(tr.duration)[0] == pytest.approx(tr.distance)
    # after the end it holds the last speed
    x_end = lead.state(tr.duration)[0]
    assert lead.state(tr.duration + 10.0) == (
        pytest.approx(x_end + 10.0 * tr.v[-1]),
        tr.v[-1],
        0.0,
    )


def test_trace_is_immutable():
    tr = load_trace("udds", 1.0)
    assert isinstance(tr, Trace)
    with pytest.raises(ValueError):
        tr.v[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        tr.dt = 2.0  # type: ignore[misc]


# ---------------------------------------------------------------- synthetic CSVs


def _write(tmp_path: Path, text: str, name: str = "trace.csv") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_irregular_sampling_resampled_exactly(tmp_path):
    t_raw = [0.0, 0.5, 2.0, 2.5, 4.0]
    rows = "".join(f"{t},{1 + 0.5 * t}\n" for t in t_raw)
    tr = load_trace(_write(tmp_path, "time,speed\n" + rows), 0.25)
    assert np.allclose(tr.t, np.arange(17) * 0.25)
    assert np.allclose(tr.v, 1 + 0.5 * tr.t)  # linear interpolation of a line is exact
    assert any("irregular" in r for r in tr.repairs)
    assert tr.fmt == "generic"
    assert tr.n_raw == 5


def test_gap_bridged_and_reported(tmp_path):
    rows = "".join(f"{t},{2.0 * t}\n" for t in [0, 1, 2, 10, 11])
    tr = load_trace(_write(tmp_path, "t,v\n" + rows), 1.0)
    assert np.allclose(tr.v, 2.0 * np.arange(12))
    (msg,) = [r for r in tr.repairs if "gap" in r]
    assert "1 gap > 2 s" in msg and "longest 8 s at t=2 s" in msg


def test_duplicate_and_decreasing_timestamps_dropped(tmp_path):
    text = "t,v\n0,0\n1,1\n1,99\n2,2\n1.5,50\n3,3\n"
    tr = load_trace(_write(tmp_path, text), 0.5)
    assert np.allclose(tr.v, tr.t)
    assert "1 duplicate timestamp dropped" in tr.repairs
    assert "1 decreasing timestamp dropped" in tr.repairs


def test_nan_and_blank_cells(tmp_path):
    text = "t,v\n0,0\n1,nan\n2,2\n,7\n3,\n4,4\n5,NaN\n6,6\n7,7\n"
    tr = load_trace(_write(tmp_path, text), 1.0)
    assert np.allclose(tr.v, np.arange(8.0))
    assert any("1 row with blank or invalid time dropped" == r for r in tr.repairs)
    assert any(r.startswith("3 blank or invalid speeds filled") for r in tr.repairs)


def test_negative_speeds_set_to_zero(tmp_path):
    text = "t,v\n0,-1\n1,1\n2,-0.5\n3,1\n"
    tr = load_trace(_write(tmp_path, text), 1.0)
    assert np.allclose(tr.v, [0.0, 1.0, 0.0, 1.0])
    assert any(r.startswith("2 negative speeds set to 0") for r in tr.repairs)


def test_bom_crlf_and_time_shift(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbfTime,Speed_MPS\r\n100,1\r\n101,2\r\n102,3\r\n")
    tr = load_trace(p, 0.5)
    assert np.allclose(tr.t, [0.0, 0.5, 1.0, 1.5, 2.0])
    assert np.allclose(tr.v, [1.0, 1.5, 2.0, 2.5, 3.0])
    assert any("shifted by -100 s" in r for r in tr.repairs)


@pytest.mark.parametrize(
    ("col", "factor"),
    [("speed_kph", 1 / 3.6), ("kph", 1 / 3.6), ("speed_kmh", 1 / 3.6), ("mph", 0.44704)],
)
def test_unit_conversion(tmp_path, col, factor):
    text = f"seconds,{col}\n0,36\n1,36\n2,36\n"
    tr = load_trace(_write(tmp_path, text), 1.0)
    assert np.allclose(tr.v, 36 * factor)


def test_accel_clipped_forward_and_backward(tmp_path):
    text = "t,v\n" + "".join(f"{k},{0 if k < 2 else 20}\n" for k in range(8))
    tr = load_trace(_write(tmp_path, text), 1.0, max_accel=4.0)
    assert np.allclose(tr.v, [0, 0, 4, 8, 12, 16, 20, 20], atol=1e-6)
    assert any("clipped to [-9, 4] m/s^2 at 4 samples" in r for r in tr.repairs)
    text = "t,v\n" + "".join(f"{k},{20 if k < 2 else 0}\n" for k in range(5))
    tr = load_trace(_write(tmp_path, text, "b.csv"), 1.0, max_decel=9.0)
    assert np.allclose(tr.v, [18, 9, 0, 0, 0], atol=1e-6)


def _rate_limit_reference(v, up, down):
    out = list(v)
    for k in range(1, len(out)):
        out[k] = min(out[k], out[k - 1] + up)
    for k in range(len(out) - 2, -1, -1):
        out[k] = min(out[k], out[k + 1] + down)
    return np.array(out)


@settings(derandomize=True, max_examples=100, deadline=None)
@given(st.lists(st.floats(0.0, 40.0), min_size=2, max_size=60))
def test_rate_limit_bounds_and_minimality(vals):
    v = np.array(vals)
    dt, a_max, d_max = 0.1, 4.0, 9.0
    out = rate_limit(v, dt, a_max, d_max)
    acc = np.diff(out) / dt
    assert np.all(acc <= a_max) and np.all(acc >= -d_max)
    assert np.all(out >= 0.0) and np.all(out <= v + 1e-12)
    assert np.allclose(out, _rate_limit_reference(v, a_max * dt, d_max * dt), atol=1e-6)


# ---------------------------------------------------------------- errors


def test_missing_file_names_path_and_shipped(tmp_path):
    p = tmp_path / "nope.csv"
    with pytest.raises(InputError) as exc:
        load_trace(p, 0.1)
    msg = str(exc.value)
    assert str(p) in msg and "udds" in msg and "real_trip" in msg
    with pytest.raises(InputError, match="not found"):
        load_trace("no_such_cycle", 0.1)


def test_no_time_column(tmp_path):
    with pytest.raises(InputError) as exc:
        load_trace(_write(tmp_path, "clock,speed\n0,1\n1,2\n"), 0.1)
    msg = str(exc.value)
    assert "time column" in msg and "'clock'" in msg and "seconds" in msg


def test_no_speed_column(tmp_path):
    with pytest.raises(InputError) as exc:
        load_trace(_write(tmp_path, "t,velocity\n0,1\n1,2\n"), 0.1)
    msg = str(exc.value)
    assert "speed column" in msg and "'velocity'" in msg and "speed_mph" in msg


@pytest.mark.parametrize("text", ["", "\n\n  \n"])
def test_empty_file(tmp_path, text):
    with pytest.raises(InputError, match="empty file"):
        load_trace(_write(tmp_path, text), 0.1)


@pytest.mark.parametrize("text", ["t,v\n", "t,v\n0,1\n", "t,v\n0,1\n0,2\nx,3\n"])
def test_too_few_rows(tmp_path, text):
    with pytest.raises(InputError, match="at least 2 rows") as exc:
        load_trace(_write(tmp_path, text), 0.1)
    assert "'t'" in str(exc.value) and "trace.csv" in str(exc.value)


def test_binary_and_non_utf8(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"t,v\n\x00\x01\x02")
    with pytest.raises(InputError, match="binary"):
        load_trace(p, 0.1)
    p.write_bytes(b"t,v\n0,1\n1,\xff\n")
    with pytest.raises(InputError, match="not UTF-8") as exc:
        load_trace(p, 0.1)
    assert str(p) in str(exc.value)


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf, "0.1"])
def test_bad_dt(dt):
    with pytest.raises(ProblemError) as exc:
        load_trace("udds", dt)
    assert exc.value.field == "trace.dt"


def test_dt_longer_than_trace(tmp_path):
    with pytest.raises(ProblemError, match=r"trace\.dt"):
        load_trace(_write(tmp_path, "t,v\n0,1\n1,2\n"), 5.0)


def test_errors_are_value_errors(tmp_path):
    with pytest.raises(ValueError):
        load_trace(tmp_path / "missing.csv", 0.1)
