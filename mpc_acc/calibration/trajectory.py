"""Whole-trajectory calibration: each model in closed loop behind the recorded leader, fitted on spacing.

Following Punzo et al. (2012, 2021: calibrate on spacing, use a global
optimiser from several starts, report the goodness of fit on data not used to
fit): the model starts from the recorded state (smoothed speed, acceleration,
gap) and runs behind the recorded leader (:mod:`mpc_acc.calibration.loop`);
its parameters, inside the bounds of :mod:`mpc_acc.calibration.models`,
minimise the RMSE of the gap over the calibration part (the first ``split`` of
the record). The optimiser is SciPy's differential evolution from ``starts``
seeds (Latin hypercube initial populations, no polish), then a bounded
Nelder-Mead from the best of them. A run that collides has the gap 0 for the
rest of the part, which the RMSE punishes. The validation part (the rest)
is run from the recorded state at the split with the fitted parameters;
:func:`validate` runs them on any other record (cross-validation across
drivers or runs).

The starts and the polishes are independent tasks: an
:class:`~mpc_acc.calibration.executor.Executor` runs them, in this process, on
local processes or on a Dask cluster, with identical results.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution, minimize

from mpc_acc.calibration.executor import Executor, SerialExecutor
from mpc_acc.calibration.gof import goodness_of_fit, rmse
from mpc_acc.calibration.loop import Run, run_model
from mpc_acc.calibration.models import model_spec
from mpc_acc.calibration.records import PairRecord
from mpc_acc.errors import ProblemError

__all__ = ["CalibrationOptions", "ModelFit", "calibrate", "split_index", "validate"]

_FAIL = 1e6  # [m] the objective of a run that gives no finite gap


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of the calibration (the same for every model and every file).

    Attributes
    ----------
    split : float
        Share of the record used to calibrate, in [0.1, 0.9]; the rest validates.
    starts : int
        Differential-evolution runs, seeds ``seed, seed + 1, ...``.
    popsize : int
        Population per parameter (SciPy's ``popsize``).
    maxiter : int
        Generations per run.
    local_maxfev : int
        Simulations of the Nelder-Mead polish.
    seed : int
        First seed.
    """

    split: float = 0.6
    starts: int = 3
    popsize: int = 5
    maxiter: int = 6
    local_maxfev: int = 40
    seed: int = 0

    def __post_init__(self) -> None:
        s = self.split
        if isinstance(s, bool) or not isinstance(s, int | float) or not (math.isfinite(s) and 0.1 <= s <= 0.9):
            raise ProblemError("--split", s, "[0.1, 0.9] (the share of the record used to calibrate)")
        for name, lo, hi in (("starts", 1, 64), ("popsize", 2, 100), ("maxiter", 0, 10_000),
                             ("local_maxfev", 0, 100_000), ("seed", 0, 2**31 - 1)):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or not lo <= val <= hi:
                raise ProblemError(f"calibration.{name}", val, f"an integer in [{lo}, {hi}]")


def split_index(rec: PairRecord, split: float) -> int:
    """The last sample of the calibration part (and the first of the validation part)."""
    return max(1, min(rec.n - 2, round(split * (rec.n - 1))))


def _objective(theta: Any, name: str, rec: PairRecord, i_end: int) -> float:
    """Gap RMSE of ``name`` with ``theta`` over samples ``0 .. i_end``."""
    run = run_model(model_spec(name), theta, rec, 0, i_end)
    r = rmse(run.gap, rec.gap[:i_end + 1])
    return r if math.isfinite(r) else _FAIL


def _start(name: str, rec: PairRecord, i_end: int, seed: int,
           opt: CalibrationOptions) -> tuple[list[float], float, int]:
    """One differential-evolution run: best parameters, objective, simulations."""
    spec = model_spec(name)
    res = differential_evolution(_objective, spec.bounds, args=(name, rec, i_end), seed=seed, popsize=opt.popsize,
                                 maxiter=opt.maxiter, polish=False, init="latinhypercube", tol=1e-4,
                                 updating="immediate")
    return [float(x) for x in res.x], float(res.fun), int(res.nfev)


def _polish(name: str, rec: PairRecord, i_end: int, x0: list[float], f0: float,
            opt: CalibrationOptions) -> tuple[list[float], float, int]:
    """Bounded Nelder-Mead from ``x0``: the better of the two, and the simulations it took."""
    if opt.local_maxfev == 0:
        return x0, f0, 0
    spec = model_spec(name)
    res = minimize(_objective, np.array(x0), args=(name, rec, i_end), method="Nelder-Mead", bounds=spec.bounds,
                   options={"maxfev": opt.local_maxfev, "xatol": 1e-6, "fatol": 1e-6})
    x = np.clip(res.x, spec.lo, spec.hi)
    f = _objective(x, name, rec, i_end)
    if f < f0:
        return [float(v) for v in x], f, int(res.nfev) + 1
    return x0, f0, int(res.nfev) + 1


@dataclass(frozen=True, eq=False)
class ModelFit:
    """A model calibrated on one record.

    Attributes
    ----------
    model : str
        Its name.
    params : dict
        Parameter name -> fitted value (inside ``bounds``).
    bounds : dict
        Parameter name -> ``[lo, hi]``.
    calibration, validation : dict
        Goodness of fit (:func:`~mpc_acc.calibration.gof.goodness_of_fit`) on the two parts.
    simulations : int
        Closed-loop runs the calibration took.
    starts : tuple of float
        Best calibration RMSE of each differential-evolution start.
    split_s : float
        Time of the split [s].
    cal_run, val_run : Run
        The runs on the two parts (not in the JSON).
    """

    model: str
    params: dict[str, float]
    bounds: dict[str, list[float]]
    calibration: dict[str, float]
    validation: dict[str, float]
    simulations: int
    starts: tuple[float, ...]
    split_s: float
    cal_run: Run = field(repr=False)
    val_run: Run = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        """``model``, ``params``, ``calibration``, ``validation`` (the layout of ``mpc-acc fit --json``) and more."""
        return {"model": self.model, "params": dict(self.params), "calibration": dict(self.calibration),
                "validation": dict(self.validation), "bounds": {k: list(v) for k, v in self.bounds.items()},
                "at_bound": [k for k, v in self.params.items()
                             if math.isclose(v, self.bounds[k][0], abs_tol=1e-9)
                             or math.isclose(v, self.bounds[k][1], abs_tol=1e-9)],
                "simulations": self.simulations, "starts_rmse_gap_m": list(self.starts), "split_s": self.split_s,
                "collision": {"calibration": self.cal_run.collision, "validation": self.val_run.collision}}


def _gof(run: Run, rec: PairRecord, i0: int) -> dict[str, float]:
    sl = slice(i0, i0 + run.t.size)
    return goodness_of_fit(run.gap, rec.gap[sl], run.v, rec.v[sl])


def calibrate(rec: PairRecord, models: Sequence[str], options: CalibrationOptions | None = None,
              executor: Executor | None = None) -> list[ModelFit]:
    """Calibrate every model of ``models`` on ``rec``.

    Parameters
    ----------
    rec : PairRecord
        The record.
    models : sequence of str
        Model names (:func:`~mpc_acc.calibration.models.model_names`).
    options : CalibrationOptions, optional
        The settings; the defaults otherwise.
    executor : Executor, optional
        Where the starts and polishes run (serial by default); the results do not depend on it.

    Returns
    -------
    list of ModelFit
        In the order of ``models``.
    """
    opt = options or CalibrationOptions()
    ex = executor or SerialExecutor()
    specs = [model_spec(m) for m in models]
    i_s = split_index(rec, opt.split)
    tasks = [(s.name, rec, i_s, opt.seed + k, opt) for s in specs for k in range(opt.starts)]
    runs = ex.map(_start, tasks)
    best = []
    for j, _ in enumerate(specs):
        mine = runs[j * opt.starts:(j + 1) * opt.starts]
        b = min(range(opt.starts), key=lambda k: (mine[k][1], k))
        best.append((mine[b], [r[1] for r in mine], sum(r[2] for r in mine)))
    polished = ex.map(_polish, [(s.name, rec, i_s, b[0][0], b[0][1], opt) for s, b in zip(specs, best, strict=True)])
    out = []
    for s, (_, fs, nfev), (x, _, nloc) in zip(specs, best, polished, strict=True):
        cal = run_model(s, x, rec, 0, i_s)
        val = run_model(s, x, rec, i_s, rec.n - 1)
        out.append(ModelFit(
            model=s.name, params=s.params(x), bounds={k: [lo, hi] for k, lo, hi in zip(s.names, s.lo, s.hi,
                                                                                     strict=True)},
            calibration=_gof(cal, rec, 0), validation=_gof(val, rec, i_s), simulations=nfev + nloc + 2,
            starts=tuple(fs), split_s=float(rec.t[i_s]), cal_run=cal, val_run=val))
    return out


def validate(model: str, params: dict[str, float], rec: PairRecord) -> dict[str, float]:
    """Goodness of fit of ``model`` with ``params`` over the whole of ``rec`` (cross-validation)."""
    spec = model_spec(model)
    run = run_model(spec, [params[k] for k in spec.names], rec)
    return _gof(run, rec, 0)
