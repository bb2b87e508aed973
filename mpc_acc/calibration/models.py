"""The calibrated models: their free parameters, bounds and the controller settings they make.

Every model is one of the registry's driver models, driven unclipped (limit
profile ``none``: a driver, not an ACC law) with a detection range that never
loses the recorded leader. Bounds (the optimiser's box; every fitted value lies
inside it):

========= ============================================================================
minjerk   p [0.5, 6], P [0, 20] m, tau_d [0, 3] s, regulation_time [1, 20] s (the
          horizon of the following law, its gain); d = d_l = 6 m/s^2 (they cancel at
          the target), no cruise speed (v_set 70 m/s)
gm        c (0.01, 30], l [0, 3], m [0, 2], tau_d [0, 2] s
helly     c1 [0, 2] 1/s, c2 [0, 1] 1/s^2, alpha [0, 30] m, beta [0, 3] s, tau_d [0, 2] s;
          gamma = 0
idm       v0 [5, 60] m/s, T [0.1, 4] s, a_max [0.1, 5] m/s^2, b [0.1, 8] m/s^2, s0 [0, 15] m;
          delta = 4
========= ============================================================================

The ranges cover the values reported for human drivers and ACC systems in the
calibration literature (e.g. Punzo et al. 2021, Treiber and Kesting 2013) with room
to spare, so that a fit on a bound says something about the model, not the box.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mpc_acc.constants import MAX_SPEED
from mpc_acc.controllers.base import ControllerConfig
from mpc_acc.errors import ParameterError
from mpc_acc.limits import PROFILES

__all__ = ["DETECTION_RANGE", "MODELS", "ModelSpec", "model_names", "model_spec"]

DETECTION_RANGE = 1e6  # [m]
"""The recorded leader is always seen."""


@dataclass(frozen=True)
class ModelSpec:
    """A model's free parameters, their bounds and its fixed settings.

    Attributes
    ----------
    name : str
        Registry name of the controller.
    names : tuple of str
        Free parameters, in the optimiser's order.
    lo, hi : tuple of float
        Their bounds.
    fixed : dict
        Fixed options of the controller.
    config_fields : tuple of str
        Free parameters that are :class:`~mpc_acc.controllers.base.ControllerConfig` fields
        (the rest are controller options).
    """

    name: str
    names: tuple[str, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    fixed: dict[str, Any] = field(default_factory=dict)
    config_fields: tuple[str, ...] = ()

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """``[(lo, hi), ...]`` in the order of :attr:`names`."""
        return list(zip(self.lo, self.hi, strict=True))

    def params(self, theta: Any) -> dict[str, float]:
        """Parameter name -> value."""
        return {k: float(x) for k, x in zip(self.names, theta, strict=True)}

    def config(self, theta: Any, dt: float) -> ControllerConfig:
        """The controller settings of the parameter vector ``theta`` at step ``dt`` [s]."""
        p = self.params(theta)
        cfg: dict[str, Any] = {k: p.pop(k) for k in self.config_fields}
        return ControllerConfig(dt=dt, limits=PROFILES["none"], v_set=MAX_SPEED, detection_range=DETECTION_RANGE,
                                options={**self.fixed, **p}, **cfg)


MODELS: dict[str, ModelSpec] = {
    "minjerk": ModelSpec("minjerk", ("p", "P", "tau_d", "regulation_time"), (0.5, 0.0, 0.0, 1.0),
                         (6.0, 20.0, 3.0, 20.0), config_fields=("p", "P", "tau_d")),
    "gm": ModelSpec("gm", ("c", "l", "m", "tau_d"), (0.01, 0.0, 0.0, 0.0), (30.0, 3.0, 2.0, 2.0)),
    "helly": ModelSpec("helly", ("c1", "c2", "alpha", "beta", "tau_d"), (0.0, 0.0, 0.0, 0.0, 0.0),
                       (2.0, 1.0, 30.0, 3.0, 2.0), fixed={"gamma": 0.0}),
    "idm": ModelSpec("idm", ("v0", "T", "a_max", "b", "s0"), (5.0, 0.1, 0.1, 0.1, 0.0), (60.0, 4.0, 5.0, 8.0, 15.0),
                     fixed={"delta": 4.0}),
}
"""The calibrated models by name."""


def model_names() -> list[str]:
    """Names of the calibrated models."""
    return list(MODELS)


def model_spec(name: str) -> ModelSpec:
    """The :class:`ModelSpec` of ``name``; raises :class:`~mpc_acc.errors.ParameterError` for an unknown one."""
    if name not in MODELS:
        raise ParameterError(f"--model {name!r} unknown (allowed: {', '.join(MODELS)}, all)")
    return MODELS[name]
