"""The KKT conditions of an mpc-qp QP, in OSQP's convention (shared by the mpc-qp path tests)."""

from __future__ import annotations

import numpy as np


def kkt_violation(qp, z, y):
    """(primal, stationarity, sign) violations of the QP's KKT conditions at (z, y), OSQP's convention."""
    P, A, lb, ub = qp.P, qp.A, qp.lower, qp.upper
    Az = A @ z
    primal = max(float(np.max(lb - Az)), float(np.max(Az - ub)))
    stat = float(np.max(np.abs(P @ (z - qp.z_ref) + qp.q + A.T @ y)))
    at_up, at_lo = np.abs(Az - ub) <= 1e-7, np.abs(Az - lb) <= 1e-7
    sign = float(max(np.max(np.where(at_up, 0.0, np.maximum(y, 0.0))),
                     np.max(np.where(at_lo, 0.0, np.maximum(-y, 0.0)))))
    return primal, stat, sign


def exact_reference(cfg):
    """An mpc-qp controller that builds every QP in full (interior point only, no shield, no preparation)."""
    import dataclasses

    from mpc_acc.controllers.mpc_qp.controller import MpcQpController

    only = {"banded": 0, "fast_path": 0, "parametric": 0, "kkt_cache": 0, "step_budget": 0.0, "shield": False,
            "prepare": False}
    return MpcQpController(dataclasses.replace(cfg, solver="ipm", options={**dict(cfg.options), **only}))


def exact_first_jerk(ref, obs, t_rem):
    """The first jerk of the exact optimum of mpc-qp's QP at ``obs`` (Clarabel at 1e-12 on ``ref``'s QP)."""
    import warnings

    import qpsolvers
    import scipy.sparse as sp

    ref.plan(obs, t_rem=t_rem)
    step = ref.data
    P, A, q, lb, ub = step.P.toarray(), step.A.toarray(), step.q, step.lbd, step.ubd
    eq = lb == ub
    fin_u, fin_l = (ub < 1e20) & ~eq, (lb > -1e20) & ~eq
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x = qpsolvers.solve_qp(sp.csc_matrix(P), q, sp.csc_matrix(np.vstack([A[fin_u], -A[fin_l]])),
                               np.concatenate([ub[fin_u], -lb[fin_l]]), sp.csc_matrix(A[eq]), lb[eq],
                               solver="clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
                               max_iter=500)
    return float((x + step.z_ref)[ref.layout.iu])
