"""Jerk-commanding test controllers the shield and the lag compensation are checked against, defined once."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from mpc_acc.controllers import ControllerConfig, Observation
from mpc_acc.controllers.base import Command, Controller


class FixedJerk(Controller):
    """Commands one jerk, every step."""

    name = "fixed"

    def __init__(self, config: ControllerConfig, jerk: float, mode: str = "follow") -> None:
        super().__init__(config)
        self.jerk = jerk
        self.mode = mode

    def reset(self, obs: Observation) -> None:
        pass

    def step(self, obs: Observation) -> Command:
        return Command(jerk=self.jerk, mode=self.mode)


class Adversary(Controller):
    """Commands the largest jerk ``j_max`` (drives into the leader) or, with a seed, random jerks in +-``j_max``."""

    name = "adversary"

    def __init__(self, config: ControllerConfig, seed: int | None = None, j_max: float = 2.5) -> None:
        super().__init__(config)
        self.rng = np.random.default_rng(seed) if seed is not None else None
        self.j_max = j_max

    def reset(self, obs: Observation) -> None:
        pass

    def step(self, obs: Observation) -> Command:
        j = self.j_max if self.rng is None else float(self.rng.uniform(-self.j_max, self.j_max))
        return Command(jerk=j)


def leader_strategy(t_last: float) -> st.SearchStrategy:
    """Piecewise-constant leader accelerations in [-3, 2] m/s^2: ``(v0, times, accels)``, changes before ``t_last``."""
    return st.builds(
        lambda v0, cuts, acc: (v0, tuple([0.0, *sorted(set(cuts))]), tuple(acc[: len(set(cuts)) + 1])),
        st.floats(0.0, 40.0),
        st.lists(st.floats(0.5, t_last), min_size=0, max_size=6),
        st.lists(st.floats(-3.0, 2.0), min_size=7, max_size=7),
    )
