"""The approach problem: a follower closing on a leader, as a frozen dataclass.

Loaded from TOML (see ``problems/README.md``)::

    [follower]  speed, accel          # m/s, m/s^2
    [leader]    gap, speed, accel     # m (initial headway S0), m/s, m/s^2
    [driver]    P, tau_d, d, d_l      # m, s, m/s^2, m/s^2 (Eq. 12)
                p  or  tf             # reaching-time factor or time [s]
    [limits]    profile               # jis-d0801 | iso-15622-2018 | none
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mpc_acc.approach.headway import target_headway
from mpc_acc.catalog import resolve
from mpc_acc.constants import MAX_ACCEL, MAX_DECEL, MAX_SPEED, MIN_DECEL, MIN_GAP, MIN_P, MIN_TF
from mpc_acc.errors import ProblemError
from mpc_acc.limits import PROFILES, LimitProfile, get_profile
from mpc_acc.schema import Field, Schema, apply_overrides, read_toml, validate

__all__ = [
    "APPROACH_SCHEMA",
    "DEFAULT_DECEL",
    "EXCLUSIVE",
    "Approach",
    "approach_from_dict",
    "load_approach",
]

DEFAULT_DECEL = 6.0
"""Default maximum deceleration d = d_l [m/s^2]; equal values cancel in Eq. 12."""

MAX_GAP = 10_000.0
"""Largest initial headway [m] (far beyond any sensor's range)."""

MAX_P = 50.0
"""Largest reaching-time factor p."""

MAX_TF = 3600.0
"""Longest reaching time [s], given or from tf = p L / dv (the quintic's coefficients shrink as 1 / tf^5)."""


APPROACH_SCHEMA: Schema = {
    "problem": {
        "name": Field("str", default=""),
        "description": Field("str", default=""),
    },
    "follower": {
        "speed": Field(lo=0.0, hi=MAX_SPEED, unit="m/s"),
        "accel": Field(lo=-MAX_DECEL, hi=MAX_ACCEL, unit="m/s^2", default=0.0),
    },
    "leader": {
        "gap": Field(lo=MIN_GAP, hi=MAX_GAP, unit="m"),
        "speed": Field(lo=0.0, hi=MAX_SPEED, unit="m/s"),
        "accel": Field(lo=-MAX_DECEL, hi=MAX_ACCEL, unit="m/s^2", default=0.0),
    },
    "driver": {
        "P": Field(lo=0.0, hi=100.0, unit="m"),
        "tau_d": Field(lo=0.0, hi=10.0, unit="s"),
        "d": Field(lo=MIN_DECEL, hi=MAX_DECEL, unit="m/s^2", default=DEFAULT_DECEL),
        "d_l": Field(lo=MIN_DECEL, hi=MAX_DECEL, unit="m/s^2", default=DEFAULT_DECEL),
        "p": Field(lo=MIN_P, hi=MAX_P, default=None),
        "tf": Field(lo=MIN_TF, hi=MAX_TF, unit="s", default=None),
    },
    "limits": {
        "profile": Field("str", choices=tuple(sorted(PROFILES)), default="jis-d0801"),
    },
}

EXCLUSIVE = {("driver", "p"): ("driver", "tf"), ("driver", "tf"): ("driver", "p")}
"""Overriding one of these removes the other."""


@dataclass(frozen=True)
class Approach:
    """One approach of a follower to a leader (the paper's Eqs. 11-14).

    The follower starts at position 0; the leader starts ``gap`` ahead and keeps
    its acceleration constant. Exactly one of ``p`` and ``tf`` is set.

    Attributes
    ----------
    v_f0 : float
        Follower initial speed [m/s].
    a_f0 : float
        Follower initial acceleration [m/s^2].
    gap0 : float
        Initial headway S0 [m].
    v_l0 : float
        Leader initial speed [m/s].
    a_l0 : float
        Leader acceleration [m/s^2], constant.
    P : float
        Headway at standstill [m].
    tau_d : float
        Reaction time [s].
    d : float
        Follower maximum deceleration in Eq. 12 [m/s^2], positive.
    d_l : float
        Leader maximum deceleration in Eq. 12 [m/s^2], positive.
    p : float or None
        Reaching-time factor, tf = p L / dv.
    tf_given : float or None
        Reaching time [s] given directly.
    limits : LimitProfile
        The ACC limits.
    name : str
        A label (the file stem when loaded from a file).
    source : str or None
        The file it came from, for error messages.
    """

    v_f0: float
    a_f0: float
    gap0: float
    v_l0: float
    a_l0: float
    P: float
    tau_d: float
    d: float = DEFAULT_DECEL
    d_l: float = DEFAULT_DECEL
    p: float | None = None
    tf_given: float | None = None
    limits: LimitProfile = PROFILES["jis-d0801"]
    name: str = ""
    source: str | None = None

    def __post_init__(self) -> None:
        src = self.source
        if (self.p is None) == (self.tf_given is None):
            raise ProblemError(
                "driver.p", self.p, "exactly one of driver.p and driver.tf", src,
                reason="give the reaching time either as p or as tf",
            )
        if self.p is not None:
            if self.L <= 0.0:
                raise ProblemError(
                    "leader.gap", self.gap0,
                    f"> P + tau_d v_l0 = {self.gap0 - self.L:g} m when driver.p is used",
                    src, reason="the follower is already inside the target headway (L <= 0)",
                )
            if self.dv <= 0.0:
                raise ProblemError(
                    "follower.speed", self.v_f0,
                    f"> leader.speed = {self.v_l0:g} m/s when driver.p is used (or give driver.tf)",
                    src, reason="tf = p L / dv needs a follower faster than the leader",
                )
        if not MIN_TF <= self.tf <= MAX_TF:  # from p, tf also depends on L and dv, either of which may be tiny
            if self.p is None:
                raise ProblemError("driver.tf", self.tf_given, f"[{MIN_TF:g}, {MAX_TF:g}] s", src)
            raise ProblemError(
                "driver.p", self.p, f"tf = p L / dv in [{MIN_TF:g}, {MAX_TF:g}] s (here L = {self.L:g} m, "
                f"dv = {self.dv:g} m/s)", src, reason=f"gives tf = {self.tf:g} s",
            )
        if self.a_l0 < 0.0 and self.v_l0 + self.a_l0 * self.tf < 0.0:
            t_stop = self.v_l0 / -self.a_l0
            raise ProblemError(
                "leader.accel", self.a_l0,
                f">= {-self.v_l0 / self.tf:g} m/s^2 for tf = {self.tf:g} s",
                src,
                reason=f"the leader would stop at t = {t_stop:g} s, before tf; the closed form "
                "assumes a constant leader acceleration",
            )

    @property
    def L(self) -> float:
        """Initial gap in excess of the proper headway at the leader's speed [m].

        ``L = S0 - S(v_l0, v_l0)``; with ``d = d_l`` this is the paper's
        ``L = S0 - P - tau_d v_l0`` (Eq. 14).
        """
        return self.gap0 - self.headway(self.v_l0, self.v_l0)

    @property
    def dv(self) -> float:
        """Initial relative speed v_f0 - v_l0 [m/s]."""
        return self.v_f0 - self.v_l0

    @property
    def da(self) -> float:
        """Initial relative acceleration a_f0 - a_l0 [m/s^2]."""
        return self.a_f0 - self.a_l0

    @property
    def tf(self) -> float:
        """Reaching time [s]: ``tf_given`` or the law tf = p L / dv (Eq. 17)."""
        if self.tf_given is not None:
            return self.tf_given
        if self.p is None:  # pragma: no cover - excluded by __post_init__
            raise ProblemError("driver.p", None, "a positive number", self.source)
        return self.p * self.L / self.dv

    def headway(self, v: float, v_l: float) -> float:
        """Proper headway S of Eq. 12 [m] at follower speed ``v`` and leader speed ``v_l``."""
        return target_headway(v, v_l, self.P, self.tau_d, self.d, self.d_l)

    def leader_state(self, t: float) -> tuple[float, float, float]:
        """Leader (position, speed, acceleration) at time ``t`` (constant acceleration)."""
        return (
            self.gap0 + self.v_l0 * t + 0.5 * self.a_l0 * t * t,
            self.v_l0 + self.a_l0 * t,
            self.a_l0,
        )

    def target_state(self, tf: float | None = None) -> tuple[float, float, float]:
        """The follower's target (x, v, a) at ``tf`` (Eq. 13 for ``d = d_l``)."""
        t = self.tf if tf is None else tf
        xl, vl, al = self.leader_state(t)
        return xl - self.headway(vl, vl), vl, al

    def with_tf(self, tf: float) -> Approach:
        """The same approach with the reaching time given directly."""
        return replace(self, p=None, tf_given=tf)

    def as_dict(self) -> dict[str, Any]:
        """The problem in the file's sections (for JSON output)."""
        driver: dict[str, Any] = {"P": self.P, "tau_d": self.tau_d, "d": self.d, "d_l": self.d_l}
        if self.p is not None:
            driver["p"] = self.p
        else:
            driver["tf"] = self.tf_given
        return {
            "follower": {"speed": self.v_f0, "accel": self.a_f0},
            "leader": {"gap": self.gap0, "speed": self.v_l0, "accel": self.a_l0},
            "driver": driver,
            "limits": {"profile": self.limits.name},
        }


def approach_from_dict(
    data: dict[str, Any], source: str | None = None, name: str = ""
) -> Approach:
    """Build an :class:`Approach` from parsed TOML, validating every field."""
    v = validate(data, APPROACH_SCHEMA, source)
    f, ld, dr = v["follower"], v["leader"], v["driver"]
    if dr["p"] is not None and dr["tf"] is not None:
        raise ProblemError(
            "driver.tf", dr["tf"], "only one of driver.p and driver.tf", source,
            reason="both p and tf are given",
        )
    if dr["p"] is None and dr["tf"] is None:
        raise ProblemError("driver.p", None, "driver.p (tf = p L / dv) or driver.tf [s]", source)
    prof = get_profile(v["limits"]["profile"], source=source)
    return Approach(
        v_f0=f["speed"],
        a_f0=f["accel"],
        gap0=ld["gap"],
        v_l0=ld["speed"],
        a_l0=ld["accel"],
        P=dr["P"],
        tau_d=dr["tau_d"],
        d=dr["d"],
        d_l=dr["d_l"],
        p=dr["p"],
        tf_given=dr["tf"],
        limits=prof,
        name=v["problem"]["name"] or name,
        source=source,
    )


def load_approach(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Approach:
    """Load and validate an approach problem from a TOML file.

    Parameters
    ----------
    path : str or Path
        The problem file.
    overrides : list of str
        ``section.field=value`` items (the CLI's ``--set``), validated like the
        file; ``driver.p`` replaces ``driver.tf`` and vice versa.

    Raises
    ------
    InputError
        If the file cannot be read or parsed, or a field or override is unknown.
    ProblemError
        If a field is missing or out of range (names the file, field, value, range).
    """
    p = resolve(path)
    data = read_toml(p)
    data = apply_overrides(data, list(overrides), APPROACH_SCHEMA, EXCLUSIVE)
    src = str(p) + (" (with --set)" if overrides else "")
    return approach_from_dict(data, source=src, name=p.stem)
