"""The physical bounds every input is checked against, defined once with their units.

They bound what a problem file, a ``--set`` override or the Python API may
describe (a leader, a follower, a driver); they are not comfort limits (those
are the limit profiles of :mod:`mpc_acc.limits`).
"""

from __future__ import annotations

__all__ = [
    "MAX_ACCEL",
    "MAX_ACTUATOR_LAG",
    "MAX_DECEL",
    "MAX_SPEED",
    "MAX_STEPS",
    "MIN_DECEL",
    "MIN_DT",
    "MIN_GAP",
    "MIN_LAG",
    "MIN_P",
    "MIN_PERIOD",
    "MIN_RATE",
    "MIN_TF",
]

MAX_SPEED = 70.0
"""Highest speed of any vehicle [m/s] (252 km/h, beyond any road vehicle in ACC)."""

MAX_ACCEL = 10.0
"""Highest acceleration of any vehicle [m/s^2] (beyond any road car's traction)."""

MAX_DECEL = 15.0
"""Highest deceleration of any vehicle, as a positive number [m/s^2] (well beyond tyre-road friction)."""

# The smallest positive values: below them a quantity is either zero or nonsense (a subnormal
# 5e-324 m/s^2 acceleration took 1e325 s to reach a speed and turned the leader into NaN).

MIN_DECEL = 0.5
"""Lowest maximum deceleration of a vehicle, d and d_l of Eq. 12 [m/s^2] (0.05 g: any road vehicle brakes harder)."""

MIN_RATE = 0.05
"""Gentlest braking or acceleration of a leader profile and of a trace's bounds [m/s^2] (coasting is about 0.1)."""

MIN_GAP = 0.1
"""Smallest initial or cut-in gap [m] (closer is a collision for any sensor)."""

MIN_DT = 1e-3
"""Shortest control step [s] (1 kHz, beyond any ACC controller; the run's memory grows as 1 / dt)."""

MAX_STEPS = 1_000_000
"""Most control steps of a run, duration / dt (about 0.4 GB of recorded arrays; ten hours at dt = 0.036 s)."""

MIN_TF = 0.1
"""Shortest reaching time of an approach [s] (the quintic's coefficients grow as 1 / tf^5)."""

MIN_P = 0.1
"""Smallest reaching-time factor p of tf = p L / dv (the paper's range is [5/3, 5/2])."""

MIN_PERIOD = 1.0
"""Shortest period of a sinusoidal leader [s] (a speed oscillation faster than 1 Hz is not vehicle motion)."""

MIN_LAG = 1e-3
"""Shortest nonzero actuator time constant [s] (below it the lag is none: give 0)."""

MAX_ACTUATOR_LAG = 2.0
"""Longest actuator time constant of the follower [s] (real vehicles have 0.2-0.5 s)."""
