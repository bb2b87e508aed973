"""The physical bounds every input is checked against, defined once with their units.

They bound what a problem file, a ``--set`` override or the Python API may
describe (a leader, a follower, a driver); they are not comfort limits (those
are the limit profiles of :mod:`mpc_acc.limits`).
"""

from __future__ import annotations

__all__ = ["MAX_ACCEL", "MAX_ACTUATOR_LAG", "MAX_DECEL", "MAX_SPEED"]

MAX_SPEED = 70.0
"""Highest speed of any vehicle [m/s] (252 km/h, beyond any road vehicle in ACC)."""

MAX_ACCEL = 10.0
"""Highest acceleration of any vehicle [m/s^2] (beyond any road car's traction)."""

MAX_DECEL = 15.0
"""Highest deceleration of any vehicle, as a positive number [m/s^2] (well beyond tyre-road friction)."""

MAX_ACTUATOR_LAG = 2.0
"""Longest actuator time constant of the follower [s] (real vehicles have 0.2-0.5 s)."""
