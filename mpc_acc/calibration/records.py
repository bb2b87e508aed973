"""What the readers return: a recorded run (a platoon or one pair) and one follower's record.

A :class:`Run` holds the columns of a file as read (time from 0, every vehicle's
speed, every spacing) and the repairs made to them; :meth:`Run.follower`
cuts one leader-follower pair out of it as a :class:`PairRecord`, the input of
the episode fits and of the whole-trajectory calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["FloatArray", "PairRecord", "Run"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Run:
    """A recorded run: ``n`` vehicles in a string, vehicle 1 leading.

    Attributes
    ----------
    name : str
        The file stem or the shipped name.
    source : str
        The file read.
    fmt : {"openacc", "pair"}
        The layout detected.
    t : ndarray
        Sample times [s], from 0, uniform.
    dt : float
        Sample interval [s].
    speeds : tuple of ndarray
        ``speeds[i]`` is the speed of vehicle ``i + 1`` [m/s] (raw GNSS Doppler for OpenACC).
    spacings : tuple of ndarray
        ``spacings[i]`` is the bumper-to-bumper gap between vehicles ``i + 1`` and ``i + 2`` [m]
        (OpenACC ``IVS(i+1)``).
    drivers : tuple of str
        ``"Human"``, ``"ACC"`` or ``"unknown"`` per vehicle (the most frequent value of ``Driverk``).
    vehicles : tuple of str
        Vehicle names from the metadata (``Vehicle_order``), or ``"vehicle k"``.
    repairs : tuple of str
        Every repair made on reading (time origin, dropped rows, resampling).
    columns : tuple of str
        The file's column names of ``speeds`` then ``spacings`` (``""`` for a vehicle the file lacks).
    """

    name: str
    source: str
    fmt: str
    t: FloatArray
    dt: float
    speeds: tuple[FloatArray, ...]
    spacings: tuple[FloatArray, ...]
    drivers: tuple[str, ...] = ()
    vehicles: tuple[str, ...] = ()
    repairs: tuple[str, ...] = ()
    columns: tuple[str, ...] = ()

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles, the leader included."""
        return len(self.speeds)

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.t[-1])


@dataclass(frozen=True, eq=False)
class PairRecord:
    """One follower behind its leader, sampled uniformly from ``t = 0`` (SI units).

    The leader is reconstructed so that the record is kinematically consistent:
    its position is the follower's (the integral of the follower's recorded
    speed) plus the recorded gap, and its speed and acceleration are the
    smoothed derivatives of that position. A model that reproduced the
    follower's recorded speed would then reproduce the recorded gap exactly;
    with the leader's own GNSS speed (``v_l_raw``) it would not (the OpenACC
    speeds and spacings of a pair drift apart by up to ~90 m over 300 s on the
    Vicolungo run).

    Attributes
    ----------
    name : str
        ``"<run>:<k>"``.
    source : str
        The file read.
    follower : int
        Vehicle index ``k`` of the follower (2 for the first follower).
    t : ndarray
        Times [s].
    gap : ndarray
        Recorded gap [m] (``IVS(k-1)``).
    v : ndarray
        Follower's recorded speed [m/s].
    a : ndarray
        Follower's acceleration [m/s^2], Savitzky-Golay derivative of ``v``.
    v_smooth : ndarray
        Follower's speed smoothed by the same filter [m/s].
    x : ndarray
        Follower's position [m], the trapezoidal integral of ``v`` (0 at ``t = 0``).
    x_l : ndarray
        Leader's position [m], ``x + gap``.
    v_l, a_l : ndarray
        Leader's speed [m/s] and acceleration [m/s^2]: smoothed derivatives of ``x_l``.
    v_l_raw : ndarray
        Leader's recorded speed [m/s].
    driver : str
        ``"Human"``, ``"ACC"`` or ``"unknown"``.
    window_s : float
        Savitzky-Golay window [s] used.
    repairs : tuple of str
        The run's repairs that concern this pair, and the pair's own notes.
    """

    name: str
    source: str
    follower: int
    t: FloatArray
    gap: FloatArray
    v: FloatArray
    a: FloatArray
    v_smooth: FloatArray
    x: FloatArray
    x_l: FloatArray
    v_l: FloatArray
    a_l: FloatArray
    v_l_raw: FloatArray
    driver: str = "unknown"
    window_s: float = 2.0
    repairs: tuple[str, ...] = field(default=())

    @property
    def dt(self) -> float:
        """Sample interval [s]."""
        return float(self.t[1] - self.t[0])

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.t[-1])
