"""Typed options of mpc-nlp (``config.options``) and the cost weights they define.

The weights are flat options named like mpc-qp's where they mean the same
(``w_u``, ``w_gap``, ``w_v``, ``w_a``, ``terminal_gain``,
``terminal_gain_reg``, ``w_cruise_v``, ``w_cruise_a``, ``slack_lin``,
``slack_quad``), so ``--set controller.options.w_u=2`` works for both
controllers. :class:`NlpWeights` is the same weights as one object (built
from the options with :meth:`NlpWeights.from_options`); an ``NlpWeights``
passed as the option ``weights`` is expanded into the flat options.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Self

from mpc_acc.controllers.options import Options, option
from mpc_acc.errors import ParameterError

__all__ = ["JERK_OUTPUTS", "TRANSCRIPTIONS", "MpcNlpOptions", "NlpWeights"]

TRANSCRIPTIONS = ("exact", "radau")
"""Transcriptions of the dynamics (see :mod:`~mpc_acc.controllers.mpc_nlp.transcription`)."""

JERK_OUTPUTS = ("interpolated", "stage")
"""Readouts of the commanded jerk with uniform stages (see :meth:`MpcNlpController.step`)."""

IpoptPairs = tuple[tuple[str, str | int | float], ...]

_IPOPT_ALLOWED = "a table of IPOPT option names to strings or numbers"


def _ipopt_pairs(value: Any, owner: str) -> IpoptPairs:
    """IPOPT options as ``(name, value)`` pairs (an immutable field) from a mapping or pairs."""
    bad = ParameterError(f"controller.options.ipopt = {value!r} out of range for {owner} (allowed: {_IPOPT_ALLOWED})")
    items: Iterable[Any] = value.items() if isinstance(value, Mapping) else value
    try:
        pairs = tuple((k, v) for k, v in items)
    except (TypeError, ValueError):
        raise bad from None
    for k, v in pairs:
        if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, str | int | float):
            raise bad
    return pairs


@dataclass(frozen=True)
class MpcNlpOptions(Options):
    """Options of mpc-nlp; every field is checked by :meth:`Options.from_mapping`.

    The jerk weight ``w_u = 1`` fixes the scale of the other weights.
    """

    transcription: str = option(
        "exact", choices=TRANSCRIPTIONS,
        doc="dynamics as the exact constant-jerk stage map, or as degree-3 Radau collocation (the same NLP)")
    w_u: float = option(1.0, lo=0.0, lo_open=True, doc="weight of the squared jerk, times the stage length [s^5/m^2]")
    w_gap: float = option(
        1.0, lo=0.0, doc="weight per second of (gap - S)^2 on the stages after the planned arrival [1/(m^2 s)]")
    w_v: float = option(
        1.0, lo=0.0, doc="weight per second of (v - v_l)^2 on the stages after the planned arrival [s/m^2]")
    w_a: float = option(
        1.0, lo=0.0, doc="weight per second of (a - a_l)^2 on the stages after the planned arrival [s^3/m^2]")
    # Terminal weights scaled to the horizon T: fixed ones (1e5) met the target to 1e-4 on a
    # 43 s approach but made the 5 s regulations 1e4 times stiffer than the jerk cost, and
    # IPOPT then hit max_iter (stop_and_go: 755 failures in 1200 steps). 1e7 keeps the 43 s
    # approach's terminal error below 1e-4 m (asserted by the quintic-reproduction test).
    terminal_gain: float = option(
        1e7, lo=0.0, lo_open=True,
        doc="terminal weights of an approach plan: this times the minimum-jerk stiffness 720/T^5, 192/T^3, 9/T [-]")
    # Smaller for regulation, like the QP's: at 1e7 a 5 s regulation from rest behind a leader
    # that drives off hit max_iter (stop_and_go: 536 failures).
    terminal_gain_reg: float = option(
        1e4, lo=0.0, lo_open=True,
        doc="the same for a regulation plan (T_rem = 0); geometric blend in between, by T_rem / T [-]")
    w_cruise_v: float = option(1.0, lo=0.0, doc="weight per second of (v - v_set)^2 in free cruise [s/m^2]")
    w_cruise_a: float = option(1.0, lo=0.0, doc="weight per second of a^2 in free cruise [s^3/m^2]")
    # Large: the time gap is a limit; the slack only keeps the NLP feasible when the state
    # already violates it (a cut-in).
    slack_lin: float = option(1e4, lo=0.0, doc="linear penalty of the time-gap slack [1/m]")
    slack_quad: float = option(1e5, lo=0.0, doc="quadratic penalty of the time-gap slack [1/m^2]")
    vset_slack_lin: float = option(1e2, lo=0.0, doc="linear penalty of the slack of v <= v_set when following [s/m]")
    vset_slack_quad: float = option(
        1e3, lo=0.0, doc="quadratic penalty of the slack of v <= v_set when following [s^2/m^2]")
    time_gap_margin: float = option(
        0.05, lo=0.0, doc="added to the profile's time gap in the plan (none without a time gap) [s]")
    t_arrival_max: float = option(60.0, lo=0.0, lo_open=True, doc="cap on the reaching time p L / dv [s]")
    engage_dv: float = option(0.5, lo=0.0, doc="closing speed v - v_l an approach needs to engage [m/s]")
    hold_steps: int = option(5, lo=0, doc="steps a lost leader is held on its last prediction [-]")
    uniform_stages: bool = option(False, doc="N equal stages instead of a first stage of one control step dt")
    jerk_output: str = option(
        "interpolated", choices=JERK_OUTPUTS,
        doc="uniform stages: the jerk over [0, dt] interpolated between stage means, or the first stage's")
    tol: float = option(1e-8, lo=0.0, hi=1e-2, lo_open=True, hi_open=True, doc="IPOPT's tol [-]")
    # 300, not 100: in 2,000 stress cases per lag, 458 of 462 failed steps were IPOPT at max_iter
    # 100, warm and cold, in bursts in 25 cases (a failed step's fallback makes the next warm
    # start worse); at 300 the 9 worst cases had 4 failures instead of 442, and ran faster. The
    # CPU-time budget (step_budget), not the iteration count, bounds a step's time.
    max_iter: int = option(300, lo=1, doc="IPOPT's max_iter [-]")
    # IPOPT at max_iter took 0.6-1.5 s of CPU in one step (N = 400): without a limit one failed
    # solve costs many control periods. mpc-nlp is not the real-time law (median 5-13 ms, p99
    # 27-141 ms at N = 50; a cold hard approach 30-50 ms): the default budget is two periods,
    # not mpc-qp's 20 % of one.
    step_budget: float = option(
        2.0, lo=0.0, hi=10.0, doc="time budget of a step as a fraction of dt: IPOPT's max_cpu_time is half "
        "of it for the warm call and half for a cold retry; a solve that runs out of it is a deadline miss "
        "and the step commands the fallback; 0: no limit [-]")
    warm_multipliers: bool = option(True, doc="warm-start IPOPT's multipliers too, not only the primal point")
    ipopt: tuple[tuple[str, str | int | float], ...] = option(
        (), doc="extra IPOPT options (a table name -> value), applied over the controller's own")

    def __post_init__(self) -> None:
        # A mapping given to the constructor directly becomes the immutable pairs too.
        if not isinstance(self.ipopt, tuple):
            object.__setattr__(self, "ipopt", _ipopt_pairs(self.ipopt, "mpc-nlp"))

    @classmethod
    def check(cls, name: str, value: Any, owner: str) -> Any:
        """``value`` converted to option ``name``'s type; ``ipopt`` becomes ``(name, value)`` pairs."""
        if name == "ipopt":
            return _ipopt_pairs(value, owner)
        return super().check(name, value, owner)

    @classmethod
    def describe(cls) -> list[tuple[str, str, Any, str, str]]:
        """``(name, type, default, allowed, doc)`` of every option (``ipopt``: a table)."""
        rows = super().describe()
        return [(r[0], "table", r[2], _IPOPT_ALLOWED, r[4]) if r[0] == "ipopt" else r for r in rows]

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | Self | None, owner: str,
                     defaults: Mapping[str, Any] | None = None) -> Self:
        """Validated options; an :class:`NlpWeights` under ``weights`` gives the weight options.

        Raises
        ------
        ParameterError
            An unknown key, a value out of range, a ``weights`` that is not an
            :class:`NlpWeights`, or ``weights`` together with a weight option.
        """
        if isinstance(values, Mapping) and "weights" in values:
            rest = dict(values)
            w = rest.pop("weights")
            if not isinstance(w, NlpWeights):
                raise ParameterError(f"controller.options.weights = {w!r} must be an NlpWeights for {owner}")
            flat = w.as_options()
            both = sorted(set(flat) & set(rest))
            if both:
                raise ParameterError(f"controller.options: weights and {', '.join(both)} both given for {owner}")
            values = {**flat, **rest}
        return super().from_mapping(values, owner, defaults)

    @property
    def ipopt_options(self) -> dict[str, str | int | float]:
        """The extra IPOPT options as a dict."""
        return dict(self.ipopt)

    @property
    def weights(self) -> NlpWeights:
        """The cost weights as one :class:`NlpWeights`."""
        return NlpWeights.from_options(self)


@dataclass(frozen=True)
class NlpWeights:
    """Cost weights of the NLP (jerk weight ``w_u = 1`` fixes the scale).

    The same numbers as the flat options of :class:`MpcNlpOptions` (which
    say why each default); kept for code that passes them as one object
    (``options={"weights": NlpWeights(...)}``).

    Attributes
    ----------
    terminal_gain : float
        Option ``terminal_gain``: terminal weights on ``(gap - S, v - v_l,
        a - a_l)`` of an approach plan, in units of the minimum-jerk
        stiffness ``(720/T^5, 192/T^3, 9/T)`` of the horizon ``T``.
    regulation_gain : float
        Option ``terminal_gain_reg``: the same for a regulation plan.
    stage : tuple of float
        Options ``(w_gap, w_v, w_a)``, per second on the stages after the planned arrival.
    cruise : tuple of float
        Options ``(w_cruise_v, w_cruise_a)``, per second in free cruise.
    slack : tuple of float
        Options ``(slack_lin, slack_quad)`` of the time-gap slack.
    vset_slack : tuple of float
        Options ``(vset_slack_lin, vset_slack_quad)`` of the ``v <= v_set`` slack.
    """

    terminal_gain: float = 1e7
    regulation_gain: float = 1e4
    stage: tuple[float, float, float] = (1.0, 1.0, 1.0)
    cruise: tuple[float, float] = (1.0, 1.0)
    slack: tuple[float, float] = (1e4, 1e5)
    vset_slack: tuple[float, float] = (1e2, 1e3)

    @classmethod
    def from_options(cls, o: MpcNlpOptions) -> NlpWeights:
        """The weights of a set of options."""
        return cls(terminal_gain=o.terminal_gain, regulation_gain=o.terminal_gain_reg,
                   stage=(o.w_gap, o.w_v, o.w_a), cruise=(o.w_cruise_v, o.w_cruise_a),
                   slack=(o.slack_lin, o.slack_quad), vset_slack=(o.vset_slack_lin, o.vset_slack_quad))

    def as_options(self) -> dict[str, float]:
        """The weights as flat option values (``w_u`` is not part of them)."""
        (w_gap, w_v, w_a), (cv, ca_), (sl, sq), (vl, vq) = self.stage, self.cruise, self.slack, self.vset_slack
        return {"terminal_gain": self.terminal_gain, "terminal_gain_reg": self.regulation_gain, "w_gap": w_gap,
                "w_v": w_v, "w_a": w_a, "w_cruise_v": cv, "w_cruise_a": ca_, "slack_lin": sl, "slack_quad": sq,
                "vset_slack_lin": vl, "vset_slack_quad": vq}
