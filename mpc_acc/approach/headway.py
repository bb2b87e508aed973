"""The target headway of Eq. 12: ``S(v, v_l) = P + tau_d v + v^2 / (2 d) - v_l^2 / (2 d_l)``.

``P`` is the standstill gap [m], ``tau_d`` the driver's reaction time [s], ``d``
and ``d_l`` the decelerations [m/s^2] the follower assumes for itself and for the
leader. In steady following (``v = v_l``) it is :meth:`Headway.equilibrium`::

    S = target_headway(v, v_l, P=6.0, tau_d=1.0, d=6.0, d_l=6.0)
    hw = Headway(6.0, 1.0, 6.0, 6.0)
    hw(v, v_l) == S;  hw.equilibrium(v_l);  hw.slope(v)     # dS/dv
    hw.polynomial(vv, vl)                                    # CasADi symbols too

Every function is generic over the number type (floats, numpy arrays, CasADi
expressions). The three forms of ``S`` round differently, and each law keeps the
one it always used:

:func:`target_headway`
    ``P + tau_d v + v v / (2 d) - v_l v_l / (2 d_l)``: ``ControllerConfig.headway``
    (every law's scalar ``S``: reaching time, engagement, fallbacks), minjerk,
    mpc-qp's plans, do-mpc's exact ``S``.
:meth:`Headway.equilibrium`
    ``S(v_l, v_l) = P + v_l (tau_d + v_l quad)``: mpc-qp's and do-mpc's target gap.
:meth:`Headway.polynomial`
    ``P + tau_d v + c_d v**2 - c_dl v_l**2``: mpc-nlp's NLP graph.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

__all__ = ["Headway", "target_headway"]

T = TypeVar("T", float, npt.NDArray[np.float64])


def target_headway(v: T, v_l: T, P: float, tau_d: float, d: float, d_l: float) -> T:
    """The proper headway ``S(v, v_l)`` of Eq. 12 [m], for floats or arrays alike.

    Parameters
    ----------
    v, v_l : float or ndarray
        Follower and leader speed [m/s].
    P, tau_d, d, d_l : float
        Standstill gap [m], reaction time [s], follower and leader deceleration [m/s^2].
    """
    return P + tau_d * v + v * v / (2.0 * d) - v_l * v_l / (2.0 * d_l)


@dataclass(frozen=True)
class Headway:
    """The Eq. 12 parameters with the forms of ``S`` the controllers use.

    Attributes
    ----------
    P : float
        Standstill gap [m].
    tau_d : float
        Reaction time [s].
    d, d_l : float
        Follower's and leader's assumed deceleration [m/s^2], positive.
    """

    P: float
    tau_d: float
    d: float
    d_l: float
    c_d: float = field(init=False, repr=False, compare=False)
    """The ``v^2`` coefficient of ``S``: ``0.5 / d`` [s^2/m]."""
    c_dl: float = field(init=False, repr=False, compare=False)
    """The ``-v_l^2`` coefficient of ``S``: ``0.5 / d_l`` [s^2/m]."""
    quad: float = field(init=False, repr=False, compare=False)
    """The ``v_l^2`` coefficient of ``S(v_l, v_l)``: ``1 / (2 d) - 1 / (2 d_l)`` [s^2/m]."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "c_d", 0.5 / self.d)
        object.__setattr__(self, "c_dl", 0.5 / self.d_l)
        object.__setattr__(self, "quad", self.c_d - self.c_dl)

    @classmethod
    def from_config(cls, config: Any) -> Headway:
        """From any object with ``P``, ``tau_d``, ``d``, ``d_l`` (a ``ControllerConfig``)."""
        return cls(float(config.P), float(config.tau_d), float(config.d), float(config.d_l))

    @property
    def params(self) -> tuple[float, float, float, float]:
        """``(P, tau_d, d, d_l)``."""
        return (self.P, self.tau_d, self.d, self.d_l)

    def __call__(self, v: T, v_l: T) -> T:
        """:func:`target_headway` with these parameters [m]."""
        return target_headway(v, v_l, self.P, self.tau_d, self.d, self.d_l)

    def equilibrium(self, v_l: T) -> T:
        """``S(v_l, v_l) = P + v_l (tau_d + quad v_l)`` [m] (Horner form: one rounding less per term)."""
        return self.P + v_l * (self.tau_d + v_l * self.quad)

    def polynomial(self, v: Any, v_l: Any) -> Any:
        """``S`` with the coefficients precomputed: ``P + tau_d v + c_d v**2 - c_dl v_l**2`` [m].

        The same ``S`` as :meth:`__call__` up to rounding (``0.5 / d`` is rounded
        once, then multiplied). For any number type; mpc-nlp builds its NLP graph
        with it (CasADi ``SX``), in the form that graph always had.
        """
        return self.P + self.tau_d * v + self.c_d * v**2 - self.c_dl * v_l**2

    def slope(self, v: T) -> T:
        """``dS/dv = tau_d + v / d`` at speed ``v`` [s]."""
        return self.tau_d + v / self.d
