"""Sensor faults: which readings are corrupted, when, and how.

A fault model is handed to the sensor (``simulate(scenario, faults=...)``, or
:class:`~mpc_acc.closedloop.sensor.Sensor` directly).  Every control step the
sensor passes its reading through :meth:`SensorFaults.apply`; the model decides
whether a fault is active at that step and returns the corrupted reading.  The
true state is untouched: the run records, and checks collisions on, the real gap.

=============  ====================================================================
kind           what the controller receives
=============  ====================================================================
``nan``        the sensor gives nothing: ``gap``, ``v_l``, ``a_l`` are NaN
``dropout``    no vehicle detected: ``gap = inf``
``jump``       a wrong target: ``gap`` times a factor drawn from [0.5, 3]
``nan_state``  the follower's own acceleration is NaN
``noise``      ``gap`` and ``v_l`` with Gaussian noise (``noise_gap`` m, ``noise_speed`` m/s)
``delay``      ``gap``, ``v_l``, ``a_l`` of the reading ``delay_steps`` steps earlier
=============  ====================================================================

Two models: :class:`ScheduledFaults` (a kind per step index, for tests) and
:class:`RandomFaults` (bursts started at random, for the stress runs).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from mpc_acc.controllers.base import Observation
from mpc_acc.errors import ParameterError

__all__ = ["FAULT_KINDS", "RandomFaults", "ScheduledFaults", "SensorFaults"]

FAULT_KINDS = ("nan", "dropout", "jump", "nan_state", "noise", "delay")
"""Every fault kind (see the module docstring)."""

STRESS_KINDS = ("nan", "dropout", "jump", "nan_state")
"""The kinds :class:`RandomFaults` draws by default (those of the stress runs)."""

JUMP_FACTOR = (0.5, 3.0)  # [-] range of the factor a "jump" scales the gap by


def _check_kinds(kinds: Sequence[str], where: str) -> tuple[str, ...]:
    bad = [k for k in kinds if k not in FAULT_KINDS]
    if bad:
        raise ParameterError(f"{where}: unknown fault kind {bad[0]!r} (known: {', '.join(FAULT_KINDS)})")
    return tuple(kinds)


class SensorFaults(ABC):
    """Base of the fault models: subclasses say which kind is active at each step.

    Parameters
    ----------
    rng : numpy.random.Generator, optional
        Source of the random parts (``jump`` factor, ``noise``); a generator
        seeded with 0 by default.
    delay_steps : int, optional
        How many steps old a ``delay`` reading is [steps], ``>= 1``.
    noise_gap, noise_speed : float, optional
        Standard deviations of the ``noise`` fault [m] and [m/s], ``>= 0``.

    Attributes
    ----------
    counts : dict
        Corrupted steps of the current run, by kind.
    """

    def __init__(self, rng: np.random.Generator | None = None, *, delay_steps: int = 5, noise_gap: float = 1.0,
                 noise_speed: float = 0.5) -> None:
        if isinstance(delay_steps, bool) or not isinstance(delay_steps, int) or delay_steps < 1:
            raise ParameterError(f"delay_steps = {delay_steps!r} out of range (allowed: integer >= 1)")
        for name, val in (("noise_gap", noise_gap), ("noise_speed", noise_speed)):
            if not (math.isfinite(val) and val >= 0.0):
                raise ParameterError(f"{name} = {val!r} out of range (allowed: finite >= 0)")
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.delay_steps = delay_steps
        self.noise_gap = float(noise_gap)
        self.noise_speed = float(noise_speed)
        self.counts: dict[str, int] = {}
        self._history: deque[Observation] = deque(maxlen=delay_steps + 1)
        self._step = 0

    def reset(self) -> None:
        """Start a new run: step 0, no history, no counts (the generator runs on)."""
        self._step = 0
        self._history.clear()
        self.counts = {}

    @abstractmethod
    def kind_at(self, step: int) -> str | None:
        """The fault active at control step ``step`` (0 is the first), or ``None``.

        Called once per step, in order.
        """

    def apply(self, obs: Observation) -> Observation:
        """The reading ``obs`` as the faulty sensor gives it at the next step.

        Parameters
        ----------
        obs : Observation
            What a healthy sensor reads.

        Returns
        -------
        Observation
            ``obs`` itself when no fault is active, else a corrupted copy.
        """
        step = self._step
        self._step = step + 1
        self._history.append(obs)
        kind = self.kind_at(step)
        if kind is None:
            return obs
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind == "nan":
            return replace(obs, gap=math.nan, v_l=math.nan, a_l=math.nan)
        if kind == "dropout":
            return replace(obs, gap=math.inf)
        if kind == "jump":
            return replace(obs, gap=obs.gap * float(self.rng.uniform(*JUMP_FACTOR)))
        if kind == "nan_state":
            return replace(obs, a=math.nan)
        if kind == "noise":
            return replace(obs, gap=obs.gap + float(self.rng.normal(0.0, self.noise_gap)),
                           v_l=obs.v_l + float(self.rng.normal(0.0, self.noise_speed)))
        old = self._history[0]  # "delay": the oldest reading kept, delay_steps back once the run is that long
        return replace(obs, gap=old.gap, v_l=old.v_l, a_l=old.a_l)


class ScheduledFaults(SensorFaults):
    """Faults at given steps.

    Parameters
    ----------
    schedule : mapping of int to str
        Control step index (0 is the first step) -> fault kind.
    rng, delay_steps, noise_gap, noise_speed
        See :class:`SensorFaults`.

    Examples
    --------
    NaN readings over steps 50 to 57:

    >>> faults = ScheduledFaults({k: "nan" for k in range(50, 58)})
    """

    def __init__(self, schedule: Mapping[int, str], rng: np.random.Generator | None = None, *,
                 delay_steps: int = 5, noise_gap: float = 1.0, noise_speed: float = 0.5) -> None:
        super().__init__(rng, delay_steps=delay_steps, noise_gap=noise_gap, noise_speed=noise_speed)
        _check_kinds(list(schedule.values()), "ScheduledFaults")
        self.schedule = dict(schedule)

    def kind_at(self, step: int) -> str | None:
        """The kind scheduled at ``step``, if any."""
        return self.schedule.get(step)


class RandomFaults(SensorFaults):
    """Bursts of faults started at random: NaN readings, dropouts, gap jumps, a NaN own state.

    At a step with no burst running, a burst starts with probability ``rate``;
    its kind is drawn uniformly from ``kinds`` and its length from
    ``1 .. max_burst`` steps.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the faults (the stress runs pass the case's generator).
    rate : float, optional
        Probability per step that a burst starts, in [0, 1].
    kinds : sequence of str, optional
        Kinds drawn from; the stress runs' four by default.
    max_burst : int, optional
        Longest burst [steps], ``>= 1``.
    delay_steps, noise_gap, noise_speed
        See :class:`SensorFaults`.

    Attributes
    ----------
    injected : int
        Bursts started (over every run with this object).
    """

    def __init__(self, rng: np.random.Generator, rate: float = 0.02, kinds: Sequence[str] = STRESS_KINDS,
                 max_burst: int = 19, *, delay_steps: int = 5, noise_gap: float = 1.0,
                 noise_speed: float = 0.5) -> None:
        super().__init__(rng, delay_steps=delay_steps, noise_gap=noise_gap, noise_speed=noise_speed)
        if not (0.0 <= rate <= 1.0):
            raise ParameterError(f"rate = {rate!r} out of range (allowed: [0, 1])")
        if isinstance(max_burst, bool) or not isinstance(max_burst, int) or max_burst < 1:
            raise ParameterError(f"max_burst = {max_burst!r} out of range (allowed: integer >= 1)")
        self.rate = float(rate)
        self.kinds = _check_kinds(kinds, "RandomFaults")
        if not self.kinds:
            raise ParameterError(f"RandomFaults: no fault kind given (allowed: some of {', '.join(FAULT_KINDS)})")
        self.max_burst = max_burst
        self.injected = 0
        self._left = 0
        self._kind = ""

    def reset(self) -> None:
        """Start a new run with no burst running."""
        super().reset()
        self._left = 0
        self._kind = ""

    def kind_at(self, step: int) -> str | None:
        """Draw whether a burst starts; the kind of the running burst, if any."""
        # The draws (one uniform per idle step, kind and length at a start) are those of the
        # stress runs' former observation wrapper, so a seed gives the same faults as before.
        if self._left == 0 and self.rng.random() < self.rate:
            self._kind = str(self.rng.choice(self.kinds))
            self._left = int(self.rng.integers(1, self.max_burst + 1))
            self.injected += 1
        if self._left > 0:
            self._left -= 1
            return self._kind
        return None
