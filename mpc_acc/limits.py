"""ACC functional limit profiles, as data.

A profile bounds the follower's acceleration, its jerk (optionally as a
function of speed) and the steady-state time gap. Three profiles ship:

``jis-d0801``
    The table of JIS D 0801 as quoted by Hiraoka et al. (2005), after
    ISO 15622: a <= 2.0 m/s^2, a >= -3.0 m/s^2, |jerk| <= 2.5 m/s^3,
    time gap >= 1.0 s, v_low >= 5.0 m/s, v_set >= 7.0 m/s.
``iso-15622-2018``
    The same acceleration and time-gap limits with the speed-dependent jerk
    limit of the 2018 edition of ISO 15622 as reported by open-source ACC code
    that implements it (the sunnypilot longitudinal tuning notes in
    commaai/opendbc, ``opendbc/sunnypilot/car/hyundai/longitudinal/README.md``):
    5.0 m/s^3 at 0 m/s, 4.0 at 5 m/s, 2.5 at 20 m/s and above, linear between.
``none``
    No limit at all (the paper's unconstrained problem).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mpc_acc.errors import ProblemError

__all__ = ["PROFILES", "LimitProfile", "get_profile", "profile_names"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LimitProfile:
    """Bounds on the follower's motion.

    Attributes
    ----------
    name : str
        Registry name.
    source : str
        Where the numbers come from.
    a_max : float
        Largest acceleration [m/s^2] (``inf`` for none).
    a_min : float
        Smallest acceleration, i.e. strongest deceleration [m/s^2], negative.
    jerk_speeds : tuple of float
        Breakpoints [m/s] of the piecewise-linear jerk limit (increasing).
    jerk_values : tuple of float
        Jerk limit [m/s^3] at each breakpoint, non-increasing with speed;
        held constant outside the breakpoints.
    time_gap : float
        Smallest time gap gap / v [s] (0 for none).
    v_low : float
        Lowest speed at which ACC works [m/s] (informative).
    v_set : float
        Lowest set speed a driver can choose [m/s].
    """

    name: str
    source: str
    a_max: float
    a_min: float
    jerk_speeds: tuple[float, ...]
    jerk_values: tuple[float, ...]
    time_gap: float
    v_low: float
    v_set: float

    def __post_init__(self) -> None:
        # Holding a speed needs a = 0 to be allowed; NaN fails every comparison here.
        if not self.a_min <= 0.0 <= self.a_max:
            raise ValueError(f"need a_min <= 0 <= a_max, got a_min = {self.a_min!r}, a_max = {self.a_max!r}")
        if not all(j > 0.0 for j in self.jerk_values):
            raise ValueError(f"jerk_values must be > 0 (inf for no limit), got {self.jerk_values!r}")
        if not self.time_gap >= 0.0:
            raise ValueError(f"time_gap must be >= 0, got {self.time_gap!r}")
        if len(self.jerk_speeds) != len(self.jerk_values) or not self.jerk_speeds:
            raise ValueError("jerk_speeds and jerk_values must be non-empty and of one length")
        if any(b <= a for a, b in zip(self.jerk_speeds, self.jerk_speeds[1:], strict=False)):
            raise ValueError("jerk_speeds must increase")
        if any(b > a for a, b in zip(self.jerk_values, self.jerk_values[1:], strict=False)):
            # The collocation OCP bounds jerk by its value at an upper bound of
            # the speed on each interval; that is conservative only when the
            # limit does not grow with speed.
            raise ValueError("jerk_values must not increase with speed")

    @property
    def bounded(self) -> bool:
        """Whether any limit is finite."""
        return (
            math.isfinite(self.a_max)
            or math.isfinite(self.a_min)
            or any(math.isfinite(j) for j in self.jerk_values)
            or self.time_gap > 0.0
        )

    @property
    def jerk_is_constant(self) -> bool:
        """Whether the jerk limit does not depend on speed."""
        return len(set(self.jerk_values)) == 1

    @property
    def jerk_max(self) -> float:
        """The largest jerk limit at any speed [m/s^3]."""
        return float(max(self.jerk_values))

    def jerk_limit(self, v: npt.ArrayLike) -> FloatArray:
        """Jerk limit [m/s^3] at speed ``v`` [m/s], vectorised."""
        if type(v) is float and v == v:  # the per-step scalar case, without numpy's dispatch
            return np.float64(self._jerk_limit_scalar(v))
        return np.interp(
            np.asarray(v, dtype=float),
            np.asarray(self.jerk_speeds),
            np.asarray(self.jerk_values),
        )

    def jerk_limit_at(self, v: float) -> float:
        """Jerk limit [m/s^3] at one speed [m/s], as a Python float.

        Equal to ``float(jerk_limit(v))`` bit for bit, without numpy (the per-step
        case of the controllers and the safety shield). A NaN speed gets
        ``np.interp``'s answer (NaN, or the value of a one-entry table).
        """
        v = float(v)
        if v != v:
            return float(self.jerk_limit(v))
        return self._jerk_limit_scalar(v)

    def _jerk_limit_scalar(self, v: float) -> float:
        """``np.interp`` of the jerk table at one finite or infinite speed, in Python floats."""
        xs, ys = self.jerk_speeds, self.jerk_values
        if v <= xs[0]:
            return float(ys[0])
        for i in range(1, len(xs)):
            if v <= xs[i]:
                x0, x1 = xs[i - 1], xs[i]
                return float((ys[i] - ys[i - 1]) / (x1 - x0) * (v - x0) + ys[i - 1])  # numpy's rounding
        return float(ys[-1])

    def jerk_limit_expr(self, v: Any) -> Any:
        """The jerk limit as a CasADi expression of a symbolic speed ``v``.

        Written as a sum of clipped ramps so that it is exact for the
        piecewise-linear table and works for ``SX`` and ``MX``.
        """
        import casadi as ca

        out: Any = self.jerk_values[0]
        for (v0, j0), (v1, j1) in zip(
            zip(self.jerk_speeds, self.jerk_values, strict=True),
            zip(self.jerk_speeds[1:], self.jerk_values[1:], strict=True),
            strict=False,
        ):
            ramp = ca.fmin(ca.fmax((v - v0) / (v1 - v0), 0.0), 1.0)
            out = out + (j1 - j0) * ramp
        return out

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly description (``inf`` written as ``None``)."""

        def f(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "name": self.name,
            "source": self.source,
            "a_max": f(self.a_max),
            "a_min": f(self.a_min),
            "jerk_speeds": list(self.jerk_speeds),
            "jerk_values": [f(j) for j in self.jerk_values],
            "time_gap": self.time_gap,
            "v_low": self.v_low,
            "v_set": self.v_set,
        }


_INF = math.inf

PROFILES: dict[str, LimitProfile] = {
    "jis-d0801": LimitProfile(
        name="jis-d0801",
        source=(
            "JIS D 0801 (after ISO 15622), as tabulated by Hiraoka et al. (2005), "
            "'Modeling of driver following behavior based on minimum-jerk theory'"
        ),
        a_max=2.0,
        a_min=-3.0,
        jerk_speeds=(0.0,),
        jerk_values=(2.5,),
        time_gap=1.0,
        v_low=5.0,
        v_set=7.0,
    ),
    "iso-15622-2018": LimitProfile(
        name="iso-15622-2018",
        source=(
            "ISO 15622:2018 speed-dependent jerk limit as implemented in open-source "
            "ACC code (sunnypilot longitudinal tuning, commaai/opendbc "
            "opendbc/sunnypilot/car/hyundai/longitudinal/README.md); acceleration and "
            "time-gap limits as JIS D 0801"
        ),
        a_max=2.0,
        a_min=-3.0,
        jerk_speeds=(0.0, 5.0, 20.0),
        jerk_values=(5.0, 4.0, 2.5),
        time_gap=1.0,
        v_low=5.0,
        v_set=7.0,
    ),
    "none": LimitProfile(
        name="none",
        source="no limits (the unconstrained minimum-jerk problem)",
        a_max=_INF,
        a_min=-_INF,
        jerk_speeds=(0.0,),
        jerk_values=(_INF,),
        time_gap=0.0,
        v_low=0.0,
        v_set=0.0,
    ),
}


def profile_names() -> list[str]:
    """Names of the shipped limit profiles."""
    return sorted(PROFILES)


def get_profile(name: str, *, field: str = "limits.profile", source: str | None = None) -> LimitProfile:
    """Look up a limit profile by name.

    Raises
    ------
    ProblemError
        If ``name`` is not a shipped profile.
    """
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise ProblemError(
            field, name, "one of " + ", ".join(profile_names()), source, reason="unknown limit profile"
        ) from None
