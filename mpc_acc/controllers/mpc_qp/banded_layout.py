"""The index maps of mpc-qp's stage-ordered banded KKT systems (built once per layout).

Apart from the banded paths (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded`,
:mod:`~mpc_acc.controllers.mpc_qp.paths.banded_soft`) so that the parametric maps,
which are built on the bound system, depend on the layout alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.mpc_qp.layout import QpLayout, RowKind

__all__ = ["BandedLayout", "SoftBandedLayout", "banded_layout", "chain_positions", "kkt_positions"]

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

    def entries(self, flat: IntArray) -> tuple[IntArray, IntArray]:
        """``(KKT row, KKT column)`` of flat positions in the dgbsv storage (the inverse of ``flat``)."""
        M = self.M
        col = flat % M
        return flat // M - (self.kl + self.ku) + col, col

    def col_major(self, flat: IntArray) -> IntArray:
        """The same positions in the column-major band storage (LAPACK's and the compiled kernels' own)."""
        return np.asarray(flat // self.M + (flat % self.M) * self.shape[0], dtype=np.intp)


@dataclass(frozen=True)
class SoftBandedLayout(BandedLayout):
    """Index maps of the stage-ordered banded KKT system with the slacks (see :func:`banded_layout`).

    The candidate rows are every inequality row. Those that bound one variable
    (acceleration, speed, jerk, slack bounds) are not unknowns of the system:
    while one is active it *fixes* its variable, i.e. the variable's stationarity
    row is replaced by the row itself (``c x_i = bound``) and its multiplier is
    recovered afterwards from that stationarity row. The others (the time-gap and
    set-speed rows) have a multiplier among the unknowns, like the bound rows of
    :class:`BandedLayout` (``bound_rows``, ``bound_pos``, ``a_bound``).
    """

    cand_rows: IntArray
    """Every candidate (inequality) row, in row order: the order of the path's active set."""
    mult_idx: IntArray
    """Positions in ``cand_rows`` of the rows with a multiplier unknown (``bound_rows``)."""
    fix_idx: IntArray
    """Positions in ``cand_rows`` of the rows that fix their variable."""
    fix_rows: IntArray
    """Those rows."""
    fix_var: IntArray
    """The variable each fixes (one fixing row per variable)."""
    fix_pos: IntArray
    """The KKT position of that variable (its stationarity row)."""
    fix_coef: IntArray
    """Index in the CSC values of A of the row's coefficient on its variable."""
    fix_diag: IntArray
    """Flat position of the diagonal entry ``(fix_pos, fix_pos)``."""
    stat_ent: IntArray
    """Entries (indices into ``flat[:p_src.size + n_a]``, the stationarity side) in a fixed variable's row."""
    stat_fix: IntArray
    """Which fixing row (index into ``fix_rows``) each of those entries belongs to."""
    stat_col: IntArray
    """Their KKT column."""


def chain_positions(layout: QpLayout, rows: IntArray) -> tuple[IntArray, IntArray]:
    """Where the acceleration row of ``a_{k+1}`` and the jerk row of ``u_k`` sit in ``rows``, ``k = 0..N-1``.

    For :func:`~mpc_acc.controllers.mpc_qp.kernels.untangle`, on an active set indexed
    like ``rows`` (the bound rows, or the soft layout's candidate rows); both blocks must
    be among them.
    """
    acc, jerk = layout.blocks["accel"], layout.blocks["jerk"]
    pos = np.full(layout.m, -1, dtype=np.intp)
    pos[rows] = np.arange(rows.size)
    acc_pos, jerk_pos = pos[acc.start:acc.stop], pos[jerk.start:jerk.stop]
    if acc.size != layout.N or jerk.size != layout.N or (acc_pos < 0).any() or (jerk_pos < 0).any():
        raise AssertionError("the acceleration and jerk rows must be one per stage and among the rows")
    return np.ascontiguousarray(acc_pos), np.ascontiguousarray(jerk_pos)


def kkt_positions(seq: list[tuple[bool, int]], n: int, m: int) -> tuple[int, IntArray, IntArray]:
    """``(M, position of each variable, position of each row)`` of a KKT ordering (-1: not in it).

    ``seq`` lists the unknowns in order, ``(True, row)`` for a row's multiplier and
    ``(False, column)`` for a variable.
    """
    pos_var = np.full(n, -1, dtype=np.intp)
    pos_row = np.full(m, -1, dtype=np.intp)
    for p, (is_row, i) in enumerate(seq):
        (pos_row if is_row else pos_var)[i] = p
    return len(seq), pos_var, pos_row


def _entries(pos_var: IntArray, pos_row: IntArray, p_row: IntArray, p_col: IntArray, p_src: IntArray,
             off: IntArray, a_row: IntArray, a_col: IntArray, a_src: IntArray,
             bpos: IntArray) -> tuple[IntArray, IntArray, int, int]:
    """(KKT row, KKT column) of every entry, in the order of the value sources, and the bandwidths.

    In this order: P's entries ``p_src`` and the transposes of its off-diagonal ones
    ``off``; A's entries ``a_src`` on the stationarity side, then on the constraint
    side; the diagonals ``bpos``.
    """
    r_all = np.concatenate([pos_var[p_row[p_src]], pos_var[p_col[off]],
                            pos_var[a_col[a_src]], pos_row[a_row[a_src]], bpos])
    c_all = np.concatenate([pos_var[p_col[p_src]], pos_var[p_row[off]],
                            pos_row[a_row[a_src]], pos_var[a_col[a_src]], bpos])
    return r_all, c_all, int(np.max(r_all - c_all)), int(np.max(c_all - r_all))


@overload
def banded_layout(layout: QpLayout, bounds: bool, soft: Literal[False] = False) -> BandedLayout: ...


@overload
def banded_layout(layout: QpLayout, bounds: bool, soft: Literal[True]) -> SoftBandedLayout: ...


def banded_layout(layout: QpLayout, bounds: bool, soft: bool = False) -> BandedLayout:
    """Layout of the banded KKT system, with or without the bound rows, and with or without the slacks.

    With ``soft=True`` the slacks are unknowns too and the soft and slack rows are
    candidate rows (:class:`SoftBandedLayout`, built by :func:`_soft_layout`);
    ``soft=False`` is the system described below (the banded and parametric paths').

    Unknowns, stage by stage: the multipliers of the three rows that define ``x_k``
    (initial state for ``k = 0``, else the dynamics of stage ``k - 1``), ``x_k``, (the
    multipliers of the bound rows on ``x_k``,) ``u_k`` (and the multipliers of the
    bound rows on ``u_k``). In this order every row couples only neighbouring stages,
    so the matrix is banded: kl = ku = 4 (7 with the bound rows) at any N. The slacks
    are fixed at zero and not part of it. The values come straight from the CSC data
    of P and A given to OSQP, so it is the same QP by construction. The bound rows are
    the layout's ``bound`` blocks, placed by their ``attach``.
    """
    if soft:
        return _soft_layout(layout, bounds)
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
    M, pos_var, pos_row = kkt_positions(seq, n, m)
    bound_rows = L.bound_rows if bounds else np.zeros(0, dtype=np.intp)
    # (KKT row, KKT column) of every entry and where its value comes from.
    P, A = L.P, L.A
    p_col = np.repeat(np.arange(n), np.diff(P.indptr))
    p_row = P.indices
    p_src = np.flatnonzero((pos_var[p_row] >= 0) & (pos_var[p_col] >= 0))
    off = p_src[p_row[p_src] != p_col[p_src]]
    a_col = L.A_col
    a_row = A.indices
    a_src = np.flatnonzero(pos_row[a_row] >= 0)
    if np.any(pos_var[a_col[a_src]] < 0):  # pragma: no cover - structural invariant
        raise AssertionError("banded KKT: a constraint row of the system involves a slack")
    bpos = pos_row[bound_rows]
    r_all, c_all, kl, ku = _entries(pos_var, pos_row, p_row, p_col, p_src, off, a_row, a_col, a_src, bpos)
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


def _row_stage(layout: QpLayout, row: int) -> int:
    """The stage of an inequality row: ``j`` for row ``j`` of an input block, else ``j + 1`` (a stage end)."""
    for b in layout.blocks.values():
        if b.start <= row < b.stop:
            j = (row - b.start) // b.per_stage
            return j if b.attach == "input" else j + 1
    raise IndexError(row)  # pragma: no cover - rows come from the layout


def _soft_layout(layout: QpLayout, bounds: bool) -> SoftBandedLayout:
    """The banded KKT system with the slacks as unknowns and every inequality row a candidate.

    Unknowns, stage by stage: the multipliers of the three rows that define ``x_k``,
    the multipliers of the stage's multi-variable candidate rows (time gap, set
    speed), ``x_k``, the slacks of stage end ``k``, ``u_k``. Every row still couples
    only neighbouring stages: kl = ku = 6 at any N (the bandwidth of the
    interior-point method's system, :mod:`~mpc_acc.controllers.mpc_qp.ipm`), with
    11 N + 6 unknowns. A candidate row on one variable fixes it while active (see
    :class:`SoftBandedLayout`): the first such row of a variable does, a second one
    on the same variable becomes a multiplier unknown.
    """
    L = layout
    N, n, m, r_dyn = L.N, L.n, L.m, L.r_dyn
    kinds = (RowKind.BOUND, RowKind.SOFT, RowKind.SLACK) if bounds else (RowKind.SOFT, RowKind.SLACK)
    cand = np.concatenate([np.arange(b.start, b.stop) for b in L.blocks.values() if b.kind in kinds])
    Ar = L.A.tocsr()
    Ar.sort_indices()
    kind_of = {b.name: b.kind for b in L.blocks.values()}
    single_kind = np.zeros(m, dtype=bool)
    for b in L.blocks.values():
        if kind_of[b.name] in (RowKind.BOUND, RowKind.SLACK):
            single_kind[b.start:b.stop] = True
    fixed_by = np.full(n, -1, dtype=np.intp)
    mult: list[int] = []
    fix: list[int] = []
    for r in cand.tolist():
        cols = Ar.indices[Ar.indptr[r]:Ar.indptr[r + 1]]
        if single_kind[r] and cols.size == 1 and fixed_by[cols[0]] < 0:
            fixed_by[cols[0]] = r
            fix.append(r)
        else:
            mult.append(r)
    # Stages: the slacks take the stage of the rows they appear in.
    var_stage = np.full(n, -1, dtype=np.intp)
    var_stage[:L.nx] = np.arange(L.nx) // 3
    var_stage[L.iu:L.iu + N] = np.arange(N)
    for r in cand.tolist():
        for c in Ar.indices[Ar.indptr[r]:Ar.indptr[r + 1]].tolist():
            if c >= L.isg and var_stage[c] < 0:
                var_stage[c] = _row_stage(L, r)
    slack_vars = np.arange(L.isg, n)
    if np.any(var_stage[slack_vars] < 0):  # pragma: no cover - structural invariant
        raise AssertionError("banded KKT: a slack appears in no candidate row")
    mult_stage = {r: _row_stage(L, r) for r in mult}
    seq: list[tuple[bool, int]] = []  # (is a row, index)
    for k in range(N + 1):
        first = 0 if k == 0 else r_dyn + 3 * (k - 1)
        seq += [(True, r) for r in range(first, first + 3)]
        seq += [(True, r) for r in mult if mult_stage[r] == k]
        seq += [(False, 3 * k + i) for i in range(3)]
        seq += [(False, int(c)) for c in slack_vars if var_stage[c] == k]
        if k < N:
            seq += [(False, L.iu + k)]
    M, pos_var, pos_row = kkt_positions(seq, n, m)
    if np.any(pos_var < 0):  # pragma: no cover - structural invariant
        raise AssertionError("banded KKT: a variable has no place in the soft system")
    mult_rows = np.asarray(mult, dtype=np.intp)
    fix_rows = np.asarray(fix, dtype=np.intp)
    fix_var = np.array([int(Ar.indices[Ar.indptr[r]]) for r in fix], dtype=np.intp)
    P, A = L.P, L.A
    p_col = np.repeat(np.arange(n), np.diff(P.indptr))
    p_row = P.indices
    p_src = np.arange(p_row.size)
    off = p_src[p_row != p_col]
    a_col = L.A_col
    a_row = A.indices
    a_src = np.flatnonzero(pos_row[a_row] >= 0)
    bpos = pos_row[mult_rows]
    fpos = pos_var[fix_var]
    r_all, c_all, kl, ku = _entries(pos_var, pos_row, p_row, p_col, p_src, off, a_row, a_col, a_src, bpos)
    is_mult = np.zeros(m, dtype=bool)
    is_mult[mult_rows] = True
    a_bound = np.flatnonzero(is_mult[a_row[a_src]])
    rows = np.flatnonzero(pos_row >= 0)
    eq_rows = np.setdiff1d(rows, mult_rows)
    variables = np.arange(n)
    # The stationarity side: the P entries (both triangles) and A's transpose.
    n_stat = p_src.size + off.size + a_src.size
    fix_of_pos = np.full(M, -1, dtype=np.intp)
    fix_of_pos[fpos] = np.arange(fix_rows.size)
    stat_ent = np.flatnonzero(fix_of_pos[r_all[:n_stat]] >= 0)
    fix_coef = np.array([int(A.indptr[c] + np.flatnonzero(A.indices[A.indptr[c]:A.indptr[c + 1]] == r)[0])
                         for r, c in zip(fix, fix_var.tolist(), strict=True)], dtype=np.intp)
    cand_pos = np.full(m, -1, dtype=np.intp)
    cand_pos[cand] = np.arange(cand.size)
    return SoftBandedLayout(
        M=M, kl=kl, ku=ku, shape=(2 * kl + ku + 1, M),
        flat=(kl + ku + r_all - c_all) * M + c_all,
        p_src=np.concatenate([p_src, off]), a_src=a_src, n_a=a_src.size,
        a_bound=a_bound, a_bound_row=a_row[a_src][a_bound], bound_rows=mult_rows, bound_pos=bpos,
        variables=variables, var_pos=pos_var, rows=rows, row_pos=pos_row[rows],
        eq_rows=eq_rows, eq_pos=pos_row[eq_rows],
        cand_rows=cand, mult_idx=cand_pos[mult_rows], fix_idx=cand_pos[fix_rows], fix_rows=fix_rows,
        fix_var=fix_var, fix_pos=fpos, fix_coef=fix_coef, fix_diag=(kl + ku) * M + fpos,
        stat_ent=stat_ent, stat_fix=fix_of_pos[r_all[stat_ent]], stat_col=c_all[stat_ent],
    )
