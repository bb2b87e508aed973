"""Closed-loop scenarios: an approach problem plus a moving leader, a controller and a run length.

A scenario file extends the approach format (see ``problems/README.md``)::

    [simulation] duration, dt
    [leader]     profile = "constant" | "braking" | "stop_and_go" | "sine" | "cut_in" | "trace"
                 gap, speed, accel and the profile's parameters
    [follower]   speed, accel, lag (actuator time constant of the plant)
    [controller] name, horizon, solver, arrival, v_set, detection_range, lag (the actuator lag the
                 controller assumes; default follower.lag)
    [controller.options]  any option of the chosen controller (validated by its options class)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mpc_acc.approach.problem import APPROACH_SCHEMA
from mpc_acc.catalog import resolve
from mpc_acc.closedloop.leaders import (
    BrakingLeader,
    ConstantSpeedLeader,
    CutInLeader,
    Leader,
    SineLeader,
    StopAndGoLeader,
    TraceLeader,
    load_trace,
)
from mpc_acc.constants import (
    MAX_ACCEL,
    MAX_ACTUATOR_LAG,
    MAX_DECEL,
    MAX_SPEED,
    MAX_STEPS,
    MIN_DT,
    MIN_GAP,
    MIN_LAG,
    MIN_PERIOD,
    MIN_RATE,
)
from mpc_acc.controllers.base import ControllerConfig
from mpc_acc.errors import InputError, OptionError, ProblemError
from mpc_acc.limits import PROFILES, LimitProfile, get_profile
from mpc_acc.schema import Field, Schema, apply_overrides, read_toml, validate

__all__ = ["LEADER_PROFILES", "SCENARIO_SCHEMA", "Scenario", "load_scenario", "scenario_from_dict"]

LEADER_PROFILES = ("constant", "braking", "stop_and_go", "sine", "cut_in", "trace")

SCENARIO_SCHEMA: Schema = {
    "problem": APPROACH_SCHEMA["problem"],
    "follower": {
        **APPROACH_SCHEMA["follower"],
        "lag": Field(lo=0.0, hi=MAX_ACTUATOR_LAG, unit="s", default=0.0, min_nonzero=MIN_LAG),
    },
    "leader": {
        "profile": Field("str", choices=LEADER_PROFILES, default="constant"),
        "gap": APPROACH_SCHEMA["leader"]["gap"],
        "speed": Field(lo=0.0, hi=MAX_SPEED, unit="m/s", default=0.0),
        "accel": Field(lo=-MAX_DECEL, hi=MAX_ACCEL, unit="m/s^2", default=0.0),
        "start": Field(lo=0.0, hi=1e6, unit="s", default=10.0),
        "decel": Field(lo=MIN_RATE, hi=MAX_DECEL, unit="m/s^2", default=3.0),
        "final_speed": Field(lo=0.0, hi=MAX_SPEED, unit="m/s", default=0.0),
        "cruise": Field(lo=0.0, hi=1e6, unit="s", default=10.0),
        "dwell": Field(lo=0.0, hi=1e6, unit="s", default=5.0),
        "go_accel": Field(lo=MIN_RATE, hi=MAX_ACCEL, unit="m/s^2", default=1.5),
        "amplitude": Field(lo=0.0, hi=MAX_SPEED, unit="m/s", default=2.0),
        "period": Field(lo=MIN_PERIOD, hi=1e6, unit="s", default=20.0),
        "cut_in_time": Field(lo=0.0, hi=1e6, unit="s", default=20.0),
        "cut_in_gap": Field(lo=MIN_GAP, hi=1000.0, unit="m", default=15.0),
        "new_speed": Field(lo=0.0, hi=MAX_SPEED, unit="m/s", default=15.0),
        "trace": Field("str", default=""),
        "trace_max_accel": Field(lo=MIN_RATE, hi=15.0, unit="m/s^2", default=4.0),
        "trace_max_decel": Field(lo=MIN_RATE, hi=15.0, unit="m/s^2", default=9.0),
    },
    "driver": {**APPROACH_SCHEMA["driver"], "p": replace(APPROACH_SCHEMA["driver"]["p"], default=2.367)},
    "limits": APPROACH_SCHEMA["limits"],
    "simulation": {
        "duration": Field(lo=0.0, hi=36_000.0, lo_open=True, unit="s", default=60.0),
        "dt": Field(lo=MIN_DT, hi=1.0, unit="s", default=0.1),
    },
    "controller": {
        "name": Field("str", default="mpc-qp"),
        "horizon": Field("int", lo=2, hi=1000, default=50),
        "solver": Field("str", default=""),
        "arrival": Field("str", choices=("fixed", "replan"), default="fixed"),
        "v_set": Field(lo=7.0, hi=MAX_SPEED, unit="m/s", default=30.0),
        "detection_range": Field(lo=1.0, hi=10_000.0, unit="m", default=200.0),
        "options": Field("table", default=None),
        # The actuator lag the controller assumes; default: the plant's (follower.lag).
        "lag": Field(lo=0.0, hi=MAX_ACTUATOR_LAG, unit="s", default=None, min_nonzero=MIN_LAG),
    },
    # Driver-model parameters (optional; the models validate their own ranges).
    "gm": {k: Field(default=None) for k in ("c", "l", "m", "tau_d")},
    "helly": {k: Field(default=None) for k in ("c1", "c2", "alpha", "beta", "gamma", "tau_d")},
    "idm": {k: Field(default=None) for k in ("v0", "T", "a_max", "b", "s0", "delta")},
}


@dataclass(frozen=True)
class Scenario:
    """A closed-loop run.

    Attributes
    ----------
    name : str
        Label.
    v0, a0 : float
        Follower initial speed [m/s] and acceleration [m/s^2].
    gap0 : float
        Initial headway [m].
    leader : Leader
        The vehicle ahead.
    duration, dt : float
        Run length and control step [s].
    lag : float
        Actuator time constant of the plant [s] (0: none); the controller's
        assumed one is ``config.actuator_lag`` (by default the same).
    limits : LimitProfile
        ACC limits.
    controller : str
        Registry name of the controller.
    config : ControllerConfig
        Settings handed to the scenario's controller (its ``options`` are those
        of :meth:`config_for` ``(controller)``).
    model_options : dict
        Controller name -> its options from this file: ``[controller.options]``
        for the scenario's controller, and the ``[gm]``, ``[helly]``, ``[idm]``
        sections (with their run-dependent defaults) for the driver models.
    source : str or None
        The file it came from.
    notes : tuple of str
        What the trace loader repaired, and similar remarks.
    """

    name: str
    v0: float
    a0: float
    gap0: float
    leader: Leader
    duration: float
    dt: float
    lag: float = 0.0
    limits: LimitProfile = PROFILES["jis-d0801"]
    controller: str = "mpc-qp"
    config: ControllerConfig = field(default_factory=ControllerConfig)
    source: str | None = None
    notes: tuple[str, ...] = ()
    model_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of control steps."""
        return max(1, round(self.duration / self.dt))

    def config_for(self, controller: str) -> ControllerConfig:
        """The controller settings of this run for ``controller`` (a registry name).

        The scenario's own controller gets :attr:`config`; another gets the same
        settings with the options this file gives for it (its ``[gm]``-style
        section), so that ``simulate(scenario, "gm")`` runs GM as the file says.
        """
        if controller == self.controller:
            return self.config
        return replace(self.config, options=dict(self.model_options.get(controller, {})))


def _leader(ld: dict[str, Any], dt: float, source: str | None) -> tuple[Leader, tuple[str, ...]]:
    prof = ld["profile"]
    try:
        if prof == "constant":
            return ConstantSpeedLeader(ld["speed"], ld["accel"]), ()
        if prof == "braking":
            return BrakingLeader(ld["speed"], ld["start"], ld["decel"], ld["final_speed"]), ()
        if prof == "stop_and_go":
            return StopAndGoLeader(ld["speed"], ld["cruise"], ld["decel"], ld["dwell"], ld["go_accel"]), ()
        if prof == "sine":
            return SineLeader(ld["speed"], ld["amplitude"], ld["period"]), ()
        if prof == "cut_in":
            return CutInLeader(ld["speed"], ld["cut_in_time"], ld["cut_in_gap"], ld["new_speed"], ld["accel"]), ()
        if not ld["trace"]:
            raise ProblemError("leader.trace", None, "a shipped trace name or a CSV path", source)
        trace_src: str | Path = ld["trace"]
        if source and not Path(ld["trace"]).is_absolute():
            near = Path(source.split(" (with")[0]).parent / ld["trace"]
            if near.exists():
                trace_src = near
        tr = load_trace(trace_src, dt, max_accel=ld["trace_max_accel"], max_decel=ld["trace_max_decel"])
        return TraceLeader(tr), tuple(tr.repairs)
    except ProblemError as exc:
        if exc.source is None and source is not None:
            raise ProblemError(exc.field, exc.value, exc.allowed, source) from None
        raise


def _model_options(v: dict[str, dict[str, Any]], dr: dict[str, Any], ct: dict[str, Any],
                   source: str | None) -> dict[str, dict[str, Any]]:
    """Options of every controller this file configures, validated by the controllers' option classes.

    The driver models' sections ``[gm]``, ``[helly]``, ``[idm]`` sit beneath their
    run-dependent defaults (the reaction delay and the Helly headway from
    ``[driver]``, the IDM desired speed from ``controller.v_set``);
    ``[controller.options]`` applies to ``controller.name`` and comes last.
    """
    from mpc_acc.controllers import options_class

    out: dict[str, dict[str, Any]] = {
        "gm": {"tau_d": dr["tau_d"]},
        "helly": {"alpha": dr["P"], "beta": dr["tau_d"], "tau_d": dr["tau_d"]},
        "idm": {"v0": ct["v_set"]},
    }
    for sec in ("gm", "helly", "idm"):
        out[sec].update({k: val for k, val in v[sec].items() if val is not None})
        try:
            options_class(sec).from_mapping(out[sec], owner=sec)
        except OptionError as exc:
            raise OptionError(f"{sec}.{exc.field.rsplit('.', 1)[-1]}", exc.value, exc.allowed, source,
                              reason=exc.reason) from None
    own = ct["options"] or {}
    name = ct["name"]
    merged = {**out.get(name, {}), **own}
    try:
        options_class(name).from_mapping(merged, owner=name)
    except OptionError as exc:
        raise OptionError(exc.field, exc.value, exc.allowed, source, reason=exc.reason) from None
    if "shield" in own and not isinstance(own["shield"], bool):
        raise OptionError("controller.options.shield", own["shield"], "true or false", source)
    out[name] = merged
    return out


def scenario_from_dict(data: dict[str, Any], source: str | None = None, name: str = "") -> Scenario:
    """Build a :class:`Scenario` from parsed TOML, validating every field."""
    v = validate(data, SCENARIO_SCHEMA, source)
    f, ld, dr, sim, ct = v["follower"], v["leader"], v["driver"], v["simulation"], v["controller"]
    if dr["tf"] is not None:
        raise ProblemError("driver.tf", dr["tf"], "driver.p (the closed loop replans tf = p L / dv)", source,
                           reason="a fixed tf has no meaning in a closed-loop scenario")
    limits = get_profile(v["limits"]["profile"], source=source)
    if sim["dt"] > sim["duration"]:
        raise ProblemError("simulation.dt", sim["dt"], f"<= simulation.duration = {sim['duration']:g} s", source)
    if sim["duration"] / sim["dt"] > MAX_STEPS + 0.5:  # checked before anything per step is allocated
        raise ProblemError("simulation.dt", sim["dt"], f">= simulation.duration / {MAX_STEPS:,} = "
                           f"{sim['duration'] / MAX_STEPS:g} s", source,
                           reason=f"{sim['duration'] / sim['dt']:,.0f} steps, more than {MAX_STEPS:,}")
    peak_accel = ld["amplitude"] * 2.0 * math.pi / ld["period"]
    if ld["profile"] == "sine" and peak_accel > MAX_ACCEL:
        raise ProblemError("leader.amplitude", ld["amplitude"], f"<= {MAX_ACCEL / peak_accel * ld['amplitude']:g} "
                           f"m/s for leader.period = {ld['period']:g} s", source,
                           reason=f"the leader would accelerate at up to {peak_accel:g} m/s^2 (more than "
                           f"{MAX_ACCEL:g}, any vehicle's limit)")
    leader, notes = _leader(ld, sim["dt"], source)
    from mpc_acc.controllers import controller_names, validate_solver

    if ct["name"] not in controller_names():
        raise ProblemError("controller.name", ct["name"], "one of " + ", ".join(controller_names()), source,
                           reason="unknown controller")
    try:
        solver = validate_solver(ct["name"], ct["solver"])
    except InputError as exc:
        raise ProblemError("controller.solver", ct["solver"], str(exc), source, reason="unknown solver") from None
    options = _model_options(v, dr, ct, source)
    config = ControllerConfig(
        dt=sim["dt"], horizon=ct["horizon"], limits=limits, P=dr["P"], tau_d=dr["tau_d"], d=dr["d"],
        d_l=dr["d_l"], p=dr["p"], v_set=ct["v_set"], detection_range=ct["detection_range"],
        solver=solver, arrival=ct["arrival"], options=options[ct["name"]],
        actuator_lag=f["lag"] if ct["lag"] is None else ct["lag"],
    )
    return Scenario(
        name=v["problem"]["name"] or name, v0=f["speed"], a0=f["accel"], gap0=ld["gap"], leader=leader,
        duration=sim["duration"], dt=sim["dt"], lag=f["lag"], limits=limits, controller=ct["name"],
        config=config, source=source, notes=notes, model_options=options,
    )


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load and validate a scenario file; ``overrides`` are ``section.field=value`` items."""
    p = resolve(path)
    data = read_toml(p)
    data = apply_overrides(data, list(overrides), SCENARIO_SCHEMA)
    src = str(p) + (" (with --set)" if overrides else "")
    return scenario_from_dict(data, source=src, name=p.stem)
