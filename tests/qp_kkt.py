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
