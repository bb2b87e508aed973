"""Leader vehicles: the interface, analytic speed profiles and recorded speed traces.

==================  ===================================================================
module              what
==================  ===================================================================
``base``            :class:`Leader` (``state(t) -> (x, v, a)``), bounds, validation
``profiles``        constant, braking, stop-and-go, sine, cut-in, piecewise acceleration
``traces``          :class:`Trace`, :func:`load_trace` (repairs, resampling), :class:`TraceLeader`
``trace_files``     shipped drive cycles, CSV decoding, column and unit detection
``recorded``        :class:`RecordedLeader`: the sampled run of a simulated vehicle (a platoon's predecessor)
==================  ===================================================================

Every name is importable from here (``from mpc_acc.closedloop.leaders import BrakingLeader``).
"""

from __future__ import annotations

from mpc_acc.closedloop.leaders.base import MAX_ACCEL, MAX_DECEL, MAX_SPEED, Leader
from mpc_acc.closedloop.leaders.profiles import (
    BrakingLeader,
    ConstantSpeedLeader,
    CutInLeader,
    PiecewiseAccelLeader,
    SineLeader,
    StopAndGoLeader,
)
from mpc_acc.closedloop.leaders.recorded import RecordedLeader
from mpc_acc.closedloop.leaders.trace_files import KPH, MPH, trace_names
from mpc_acc.closedloop.leaders.traces import GAP_THRESHOLD, Trace, TraceLeader, load_trace

__all__ = [
    "GAP_THRESHOLD",
    "KPH",
    "MAX_ACCEL",
    "MAX_DECEL",
    "MAX_SPEED",
    "MPH",
    "BrakingLeader",
    "ConstantSpeedLeader",
    "CutInLeader",
    "Leader",
    "PiecewiseAccelLeader",
    "RecordedLeader",
    "SineLeader",
    "StopAndGoLeader",
    "Trace",
    "TraceLeader",
    "load_trace",
    "trace_names",
]
