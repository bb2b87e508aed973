r"""mpc-nlp: minimum-jerk MPC with the exact nonlinear headway of Eq. 12, solved by IPOPT.

The controller replans every control step ``dt`` from the observation. The
optimal control problem (the shared "minimum-jerk MPC" formulation) is

.. math::

    \min w_u \sum_k u_k^2 h_k + \sum_{k \ge 1} w_{s,k} (gap_k - S(v_k, v_{l,k}))^2
    + w_{v,k} (v_k - r_{v,k})^2 + w_{a,k} (a_k - r_{a,k})^2 + \text{slack penalties}

over piecewise-constant jerk ``u_k`` on ``N`` stages of lengths ``h_k``, with
the proper headway ``S(v, v_l) = P + tau_d v + v^2 / (2 d) - v_l^2 / (2 d_l)``
kept exactly (it is quadratic in the decision variable ``v_k``, which makes the
problem a genuine NLP; a QP has to linearise it).

Time-scaled horizon
-------------------
When a leader in range is closing clearly (``dv = v - v_l > engage_dv``,
default 0.5 m/s) and the excess gap ``L = gap - S(v_l, v_l)`` is positive,
the approach "engages": the arrival is planned at ``t_arr = t + min(p L / dv,
t_arrival_max)`` (default cap 60 s; fixed at engagement, or recomputed every
step with ``config.arrival == "replan"``). After the arrival only such a clear
new approach re-engages; an arrival still ahead is dropped when the follower
gets inside the target headway (``L <= 0``: the leader braked or a car cut
in). With ``T_rem = t_arr - t`` the horizon spans ``T_h = max(T_rem, N dt)``.
The first stage is one control step ``dt`` and the other ``N - 1`` share
``T_h - dt`` equally, so the commanded jerk is exactly the plan's ``u_0``
(option ``uniform_stages`` gives ``N`` equal stages ``T_h / N``, the grid
on which the first plan is the discretised minimum-jerk approach of Eq. 14
with a known O(h^2) error). The target following state (``gap = S``,
``v = v_l``, ``a = a_l``) is tracked at the terminal stage with weights scaled
to the minimum-jerk stiffness of the horizon (``terminal_gain``) and with
stage-length-scaled weights on the stages after the planned arrival
(``t_k >= T_rem``).

When no reaching time exists (``dv <= engage_dv``: the leader is about as fast
or faster, or ``L <= 0``: already closer than the target headway) the
controller plans with ``T_rem = 0``: pure regulation to the target state,
every stage tracked. This is defined and NaN-free for any finite state.

The time gap ``gap >= (time_gap + time_gap_margin) v`` (margin 0.05 s by
default) is a soft constraint at every stage end with large penalties; the
slack only keeps the NLP feasible from a state that already violates it.

Modules
-------
The leader prediction, the reaching time, stage grid and terminal stiffness, the
engagement rule, the memory of a missing leader and the braking law and clip are
the laws' shared ones (:mod:`mpc_acc.controllers.common`); mpc-nlp's own:

:mod:`.options`        the typed options (:class:`MpcNlpOptions`) and :class:`NlpWeights`
:mod:`.transcription`  the NLP in CasADi and its IPOPT instances, built once (the CasADi import)
:mod:`.stepdata`       per step: parameters, variable bounds, warm-start guess, terminal gain
:mod:`.status`         the IPOPT calls, the warm start retried cold, :class:`NlpStatus`
:mod:`.plan`           :class:`Plan`, one open-loop solution
:mod:`.controller`     :class:`MpcNlpController`: the step, the modes and the fallback

The names below are imported on first use, so that ``from
mpc_acc.controllers.mpc_nlp.options import MpcNlpOptions`` does not import CasADi.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mpc_acc.controllers.mpc_nlp.controller import MpcNlpController
    from mpc_acc.controllers.mpc_nlp.options import MpcNlpOptions, NlpWeights
    from mpc_acc.controllers.mpc_nlp.plan import Plan
    from mpc_acc.controllers.mpc_nlp.status import NlpStatus

__all__ = ["MpcNlpController", "MpcNlpOptions", "NlpStatus", "NlpWeights", "Plan"]

_WHERE = {
    "MpcNlpController": "controller",
    "MpcNlpOptions": "options",
    "NlpWeights": "options",
    "Plan": "plan",
    "NlpStatus": "status",
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value  # once imported, a plain module attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
