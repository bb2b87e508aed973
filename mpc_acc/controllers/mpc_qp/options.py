"""mpc-qp's options: four typed groups combined in one flat :class:`MpcQpOptions`.

=================== =========================================================
group               what
=================== =========================================================
:class:`Weights`    the cost: jerk, stage and terminal tracking, cruise, slacks
:class:`Planning`   the arrival, the horizon grid, the leader model
:class:`SolvePaths` which exact direct paths run before the last resort
:class:`RealTime`   the step's time budget, the interior point's iteration cap, its backup
:class:`OsqpSettings` the OSQP instances (tolerances, polishing, ADMM settings)
=================== =========================================================

Every option is a key of ``config.options`` (``{"w_u": 2.0, "banded": False}``)
and of ``--set controller.options.NAME=value``; ``controller.options.w_u`` reads
it back. ``MpcQpOptions().weights`` etc. give the groups.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TypeVar

from mpc_acc.controllers.common.prediction import ACCEL_TIME
from mpc_acc.controllers.options import Options, option

__all__ = ["MpcQpOptions", "OsqpSettings", "Planning", "RealTime", "SolvePaths", "Weights"]

G = TypeVar("G", bound=Options)


@dataclass(frozen=True)
class Weights(Options):
    """The QP's cost (every stage weight is multiplied by the stage length)."""

    w_u: float = option(1.0, lo=0.0, lo_open=True, doc="weight of the squared jerk, the minimum-jerk cost [s^5/m^2]")
    w_gap: float = option(1.0, lo=0.0, doc="stage weight of the headway deviation from the tangent of S [1/(m^2 s)]")
    w_v: float = option(1.0, lo=0.0, doc="stage weight of the speed deviation from the leader's [s/m^2]")
    w_a: float = option(
        6.0, lo=0.0, doc="stage weight of the acceleration deviation from the leader's; 6 makes the string strictly "
        "string stable (max small-signal gain 0.979, was 1.039 at 1 between 3 and 4.5 s periods) [s^3/m^2]")
    terminal_gain: float = option(
        1e4, lo=0.0, doc="terminal weights = this times the minimum-jerk stiffness 720/T^5, 192/T^3, 9/T of the "
        "horizon T, while the arrival is the horizon end [-]")
    terminal_gain_reg: float = option(
        10.0, lo=0.0, doc="the same once the arrival lies inside the horizon (the stage weights regulate; the full "
        "gain would demand the target whatever the limits allow, and OSQP needs 1e4+ iterations) [-]")
    w_cruise_v: float = option(1.0, lo=0.0, doc="stage weight of the speed deviation from v_set in free cruise [s/m^2]")
    w_cruise_a: float = option(1.0, lo=0.0, doc="stage weight of the acceleration in free cruise [s^3/m^2]")
    slack_lin: float = option(1.0, lo=0.0, doc="linear penalty of the time-gap and set-speed slacks [1/m, s/m]")
    slack_quad: float = option(1.0, lo=0.0, doc="quadratic penalty of the time-gap and set-speed slacks [1/m^2]")


@dataclass(frozen=True)
class Planning(Options):
    """The arrival, the grid of the horizon and the leader model."""

    t_arrival_max: float = option(60.0, lo=0.0, doc="cap on the reaching time p L / dv; 0: never approach [s]")
    reengage_dv: float = option(
        0.5, lo=0.0, doc="closing speed an approach needs, first or after an arrival; smaller residuals are left "
        "to the regulation (a 1 m gap error on cut_in otherwise starts a 60 s approach) [m/s]")
    hold_steps: int = option(5, lo=0, doc="steps a missing leader (NaN) is predicted forward before it is lost [-]")
    time_gap_margin: float = option(
        0.05, lo=0.0, doc="added to the profile's time gap in the plan, so that the soft row's sloppiness and the "
        "replanning never breach the profile (without: 0.9986 s on sine_leader); none without a time gap [s]")
    slope_speed_step: float = option(
        1.0, lo=0.0, doc="the headway tangent's slope uses the leader speed rounded to this, so P rarely changes; "
        "0: each stage's predicted leader speed [m/s]")
    leader_accel_time: float = option(ACCEL_TIME, lo=0.0, doc="longest predicted acceleration phase of the leader [s]")
    regulate_inside: bool = option(
        True, doc="once the arrival is within N dt, regulate on every stage (P fixed; leaves the quintic by "
        "~0.02 m/s in the last N dt) instead of tracking from the arrival on (0.001 m/s)")
    uniform_stages: bool = option(
        False, doc="N equal stages instead of one control step dt followed by N - 1 equal ones")


@dataclass(frozen=True)
class SolvePaths(Options):
    """The exact direct paths tried before OSQP (each accepts only the QP's optimum)."""

    fast_path: bool = option(
        True, doc="closed-form terminal regulator during an approach when no inequality binds (OSQP backend "
        "only, so that the qpsolvers backends always solve the QP)")
    parametric: bool = option(
        True, doc="steady following: a recurring banded solve kept as a matrix times nine numbers (needs banded "
        "and a jerk limit that does not depend on speed)")
    steady_lane: bool = option(
        True, doc="a step the parametric path answers at the plain horizon N dt decided and recorded in one "
        "pass (mpc_acc.controllers.mpc_qp.lane), the same answer bit for bit without the general path's "
        "bookkeeping (~5 us of ~26 measured); off: every step through the solve chain (needs parametric)")
    banded: bool = option(
        True, doc="exact solve of the stage-ordered banded KKT system of the last active set of the acceleration, "
        "speed and jerk bounds (LAPACK gbtrf, linear in N)")
    banded_iter: int = option(6, lo=0, doc="primal-dual active-set updates after a rejected banded candidate [-]")
    banded_soft: bool = option(
        True, doc="after the banded path: the same exact banded solve with the slacks as unknowns, for active sets "
        "with time-gap or set-speed rows (kl = ku = 6, at most 1 + banded_iter factorisations; needs banded)")
    kkt_cache: bool = option(
        False, doc="exact solve with the cached sparse KKT factorisation of OSQP's last active set while P and A "
        "stay the same (~2 ms a factorisation, more than it saves: see docs/performance.md)")


@dataclass(frozen=True)
class RealTime(Options):
    """The time budget of a step and the interior point's iteration cap."""

    step_budget: float = option(
        0.2, lo=0.0, hi=1.0, doc="time budget of a step as a fraction of dt: a solve that cannot finish within "
        "it (the interior point's iteration cap is sized from its measured per-iteration cost; OSQP gets it as "
        "its time limit) is a deadline miss and the step commands the certified fallback; 0: no budget [-]")
    prepare: bool = option(
        True, doc="between steps (idle(), once the command is out) solve the QP of the next observation as the "
        "plant model predicts it under the command sent, so that the next step starts from that answer's "
        "active set and warm start (when only the interior point answers it, the exact solve of the set its "
        "dual shows too): on us06 the steps that reach the interior point go from 94 to 27 of 6,000 (the idle "
        "time is one more solve a step; reset() prepares the first step from the first observation); off: each "
        "step starts from the last answer")
    prepare_maps: bool = option(
        True, doc="with prepare, build the parametric map of the prepared QP's banded answer at once (idle "
        "time, 0.2-0.5 ms at N = 50), instead of after two consecutive steps answered by the same system: the "
        "next step, whose QP the preparation predicted, is then answered by the map (measured on udds: "
        "11,451 -> 12,493 of 13,690 parametric steps, each within the certificate's tolerance as the banded "
        "answers are); off: maps only from two steps alike")
    ipm_max_iter: int = option(
        100, lo=1, doc="iteration cap of the banded interior point (solver 'ipm'), with the time budget's cap; "
        "it converges in 5-16 iterations warm-started, 9-30 cold, up to 41 on the hardest QPs of 2000 "
        "stress cases, and 61-80 cold on the badly scaled QPs of horizons of 0.25-0.5 s (N = 5, terminal "
        "weights ~6e6; measured) [-]")
    ipm_backup: bool = option(
        True, doc="hand a solve the interior point fails other than by the deadline (iteration cap, "
        "numerical trouble: the badly scaled QPs of horizons under ~1.5 s) to OSQP with what is left of the "
        "budget; off: such a step commands the certified fallback [-]")
    ipm_compiled: bool = option(
        True, doc="run the interior point's iterations, the banded paths' candidates and the closed-form plan "
        "in their compiled kernels (numba; the interior point about 3x faster than numpy at N = 50, a banded "
        "candidate about 3x, the closed form about 3.5x, the same results to rounding); off, or without numba: "
        "in numpy [-]")
    ipm_riccati: bool = option(
        True, doc="in the compiled kernel, factorise the Newton system by a Riccati recursion over the stages "
        "(the slacks eliminated per stage: 3 states, 1 input) instead of the band LU: the same iterates to "
        "rounding, ~2.5x cheaper an iteration at N = 50, and it solves badly scaled QPs of short horizons on "
        "which the band LU fails; off: the band LU [-]")
    ipm_certify: bool = option(
        True, doc="with prepare: a step whose predicted QP only the interior point answered first tests the "
        "prepared answer against the method's own stopping test on its actual QP (one residual evaluation) "
        "and takes it when it passes, instead of a warm solve of 6-8 iterations (behind a leader braking at "
        "10 m/s^2: 21 of 22 such steps; a traced leader's steps rarely pass) [-]")
    miss_accel: float = option(
        3.0, lo=0.0, doc="with prepare: a step whose leader acceleration differs from the one the preparation "
        "predicted by more than this goes to the interior point at once (a leader braking hard from a constant "
        "speed changes the active set beyond the banded paths' guesses: on the 14 real-time runs all 6 such "
        "steps were answered by the interior point after failed banded candidates, 0.3-0.4 ms of them); a large "
        "value (1e9): never [m/s^2]")
    miss_gap: float = option(
        1.0, lo=0.0, doc="with prepare: the same for a gap that differs from the predicted one by more than this "
        "(a car cutting in) [m]")
    ipm_warm_centre: bool = option(
        True, doc="start the interior point's warm solves centred: the warm primal and equality multipliers, "
        "each inequality multiplier set so that every complementarity product is the start's mean (on 458 "
        "measured warm solves: worst 24 iterations and none stalled, against 2 that never converged floored "
        "alone, each then 20 wasted iterations before a cold start; 0.6 iterations more on average); off: "
        "the warm multipliers floored at 1 [-]")
    ipm_polish: bool = option(
        False, doc="hand the interior point's active set to the soft banded path's exact solve on the way "
        "(the answer is then exact to rounding, a few iterations earlier); off: on us06 at dt = 0.05 the "
        "attempts cost more than the iterations they save (median interior-point step 2.3 ms with, 1.5 "
        "without)")


@dataclass(frozen=True)
class OsqpSettings(Options):
    """The two OSQP instances (fast: warm steps; robust: cold starts and retries)."""

    eps: float = option(
        1e-2, lo=0.0, hi=1.0, lo_open=True, doc="ADMM tolerance of the fast instance before polishing (the robust "
        "one uses min(eps, 1e-3)); polishing makes the result exact for the detected active set [-]")
    eps_retry: float = option(
        1e-6, lo=0.0, hi=1.0, lo_open=True, doc="tolerance of the re-solve when polishing fails (the eps-accurate "
        "point is kept should that not converge and not reduce the residuals) [-]")
    polish: bool = option(True, doc="polish the fast instance's solutions (the robust one always polishes)")
    polish_refine_iter: int = option(
        3, lo=0, doc="polishing refinement passes (one left 2e-2 m/s^3 in the first jerk of regulation QPs at "
        "N = 10) [-]")
    osqp_scaling: int = option(
        1, lo=0, doc="Ruiz passes of the fast instance (the robust one has 10: cold plans converge in 400-1300 "
        "iterations instead of 1000-8000, but each matrix update costs ~90 us more) [-]")
    max_iter: int = option(20000, lo=1, doc="ADMM iteration limit of each solve [-]")
    rho: float = option(0.1, lo=0.0, lo_open=True, doc="ADMM step size rho [-]")
    sigma: float = option(1e-6, lo=0.0, lo_open=True, doc="ADMM regularisation sigma [-]")
    alpha: float = option(1.6, lo=0.0, hi=2.0, lo_open=True, hi_open=True, doc="ADMM relaxation alpha [-]")
    adaptive_rho: bool = option(True, doc="let OSQP adapt rho")
    adaptive_rho_interval: int = option(0, lo=0, doc="iterations between rho updates; 0: OSQP's automatic [-]")
    check_termination: int = option(
        5, lo=0, doc="iterations between termination checks (OSQP's default is 25; warm steps converge in ~15) [-]")


@dataclass(frozen=True)
class MpcQpOptions(OsqpSettings, RealTime, SolvePaths, Planning, Weights):
    """Every option of mpc-qp, flat.

    The fields of :class:`Weights`, :class:`Planning`, :class:`SolvePaths`,
    :class:`RealTime` and :class:`OsqpSettings`, in that order.
    """

    def group(self, cls: type[G]) -> G:
        """The values of one group (``options.group(Weights)``)."""
        return cls(**{f.name: getattr(self, f.name) for f in dataclasses.fields(cls)})

    @property
    def weights(self) -> Weights:
        """The cost options."""
        return self.group(Weights)

    @property
    def planning(self) -> Planning:
        """The planning options."""
        return self.group(Planning)

    @property
    def solve_paths(self) -> SolvePaths:
        """The solve-path switches."""
        return self.group(SolvePaths)

    @property
    def real_time(self) -> RealTime:
        """The time budget and the interior point's cap."""
        return self.group(RealTime)

    @property
    def osqp(self) -> OsqpSettings:
        """The OSQP settings."""
        return self.group(OsqpSettings)
