"""The index maps of mpc-qp's stage-ordered banded KKT system (built once per layout).

Apart from the banded path (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded`) so that
the parametric maps, which are built on the same system, depend on the layout alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.mpc_qp.layout import QpLayout

__all__ = ["BandedLayout", "banded_layout"]

IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class BandedLayout:
    """Index maps of a stage-ordered banded KKT system (see :func:`banded_layout`).

    ``flat`` are the positions in the flattened dgbsv array of the entries taken, in
    this order, from ``Px[p_src]``, ``Ax[a_src]`` (stationarity side), ``Ax[a_src]``
    (constraint side, entries ``a_bound`` of the rows ``a_bound_row`` masked by the
    active set) and the unit diagonals of the inactive ``bound_rows``.
    """

    M: int
    kl: int
    ku: int
    shape: tuple[int, int]
    flat: IntArray
    p_src: IntArray
    a_src: IntArray
    n_a: int
    a_bound: IntArray
    a_bound_row: IntArray
    bound_rows: IntArray
    bound_pos: IntArray
    variables: IntArray
    var_pos: IntArray
    rows: IntArray
    row_pos: IntArray
    eq_rows: IntArray
    eq_pos: IntArray


def banded_layout(layout: QpLayout, bounds: bool) -> BandedLayout:
    """Layout of the banded KKT system, with or without the bound rows.

    Unknowns, stage by stage: the multipliers of the three rows that define ``x_k``
    (initial state for ``k = 0``, else the dynamics of stage ``k - 1``), ``x_k``, (the
    multipliers of the bound rows on ``x_k``,) ``u_k`` (and the multipliers of the
    bound rows on ``u_k``). In this order every row couples only neighbouring stages,
    so the matrix is banded: kl = ku = 4 (7 with the bound rows) at any N. The slacks
    are fixed at zero and not part of it. The values come straight from the CSC data
    of P and A given to OSQP, so it is the same QP by construction. The bound rows are
    the layout's ``bound`` blocks, placed by their ``attach``.
    """
    L = layout
    N, n, m, r_dyn = L.N, L.n, L.m, L.r_dyn
    on_state = [b for b in L.bound_blocks if b.attach == "state"]
    on_input = [b for b in L.bound_blocks if b.attach == "input"]
    seq: list[tuple[bool, int]] = []  # (is a row, index)
    for k in range(N + 1):
        first = 0 if k == 0 else r_dyn + 3 * (k - 1)
        seq += [(True, r) for r in range(first, first + 3)]
        seq += [(False, 3 * k + i) for i in range(3)]
        if k > 0 and bounds:
            seq += [(True, b.start + k - 1) for b in on_state]
        if k < N:
            seq += [(False, L.iu + k)]
            if bounds:
                seq += [(True, b.start + k) for b in on_input]
    M = len(seq)
    pos_var = np.full(n, -1, dtype=np.intp)
    pos_row = np.full(m, -1, dtype=np.intp)
    for p, (is_row, i) in enumerate(seq):
        (pos_row if is_row else pos_var)[i] = p
    bound_rows = L.bound_rows if bounds else np.zeros(0, dtype=np.intp)
    # (KKT row, KKT column) of every entry and where its value comes from.
    P, A = L.P, L.A
    p_col = np.repeat(np.arange(n), np.diff(P.indptr))
    p_row = P.indices
    p_src = np.flatnonzero((pos_var[p_row] >= 0) & (pos_var[p_col] >= 0))
    off = p_src[p_row[p_src] != p_col[p_src]]
    a_col = np.repeat(np.arange(n), np.diff(A.indptr))
    a_row = A.indices
    a_src = np.flatnonzero(pos_row[a_row] >= 0)
    if np.any(pos_var[a_col[a_src]] < 0):  # pragma: no cover - structural invariant
        raise AssertionError("banded KKT: a constraint row of the system involves a slack")
    bpos = pos_row[bound_rows]
    r_all = np.concatenate([pos_var[p_row[p_src]], pos_var[p_col[off]],
                            pos_var[a_col[a_src]], pos_row[a_row[a_src]], bpos])
    c_all = np.concatenate([pos_var[p_col[p_src]], pos_var[p_row[off]],
                            pos_row[a_row[a_src]], pos_var[a_col[a_src]], bpos])
    kl = int(np.max(r_all - c_all))
    ku = int(np.max(c_all - r_all))
    # The bound rows' constraint-side entries, switched off while a bound is inactive.
    is_bound = np.zeros(m, dtype=bool)
    is_bound[bound_rows] = True
    a_bound = np.flatnonzero(is_bound[a_row[a_src]])
    rows = np.flatnonzero(pos_row >= 0)
    eq_rows = np.setdiff1d(rows, bound_rows)
    variables = np.flatnonzero(pos_var >= 0)
    return BandedLayout(
        M=M, kl=kl, ku=ku, shape=(2 * kl + ku + 1, M),
        # dgbsv storage: K[i, j] at ab[kl + ku + i - j, j] of a (2 kl + ku + 1, M) array.
        flat=(kl + ku + r_all - c_all) * M + c_all,
        p_src=np.concatenate([p_src, off]), a_src=a_src, n_a=a_src.size,
        a_bound=a_bound, a_bound_row=a_row[a_src][a_bound], bound_rows=bound_rows, bound_pos=bpos,
        variables=variables, var_pos=pos_var[variables], rows=rows, row_pos=pos_row[rows],
        eq_rows=eq_rows, eq_pos=pos_row[eq_rows],
    )
