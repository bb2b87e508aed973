"""The layout of mpc-qp's QP: its variables, its named row blocks and the sparsity of P and A.

Variables, in this order: the stage states ``(gap_k, v_k, a_k)``, ``k = 0..N``;
the jerks ``u_k``, ``k = 0..N-1``; the time-gap slacks and the set-speed slacks,
one per stage end ``k = 1..N``.

Rows, in blocks of one kind each (:class:`RowBlock`), equalities first::

    init         3   x_0 = observation                          equality
    dynamics    3N   exact zero-order hold of the triple integrator  equality
    accel        N   a_min <= a_k <= a_max (relaxed when a_0 is outside)  bound
    v_min        N   v_k >= 0                                   bound
    jerk         N   |u_k| <= jerk limit                        bound
    time_gap     N   gap_k - tg v_k + s_k >= 0                  soft
    v_set        N   v_k - sigma_k <= v_set                     soft
    slack_tg     N   s_k >= 0                                   slack
    slack_vs     N   sigma_k >= 0                               slack

A constraint is added in one place, :data:`ROW_BLOCKS`: its entries of A, its
default bounds and where it sits in the banded KKT system. The row counters,
the one-stage shift of the warm start (:attr:`QpLayout.perm_y`), the default
bounds and the banded layout (:mod:`~mpc_acc.controllers.mpc_qp.paths.banded`)
are read from the blocks. A ``bound`` block must act on one variable per row
(it becomes a row of the banded system); a ``soft`` row involves a slack.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

__all__ = ["ROW_BLOCKS", "QpLayout", "RowBlock", "RowKind", "Triplets"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


class Triplets:
    """Builder of a sparse matrix whose structure is fixed and values change.

    Entries are appended as (row, col, value); :meth:`finish` sorts them into
    CSC order once, and ``vals[order]`` maps the (possibly updated) value vector
    to the CSC data array. Explicit zeros are kept so that the sparsity pattern
    never changes (OSQP's ``update(Px=, Ax=)`` needs that).
    """

    def __init__(self) -> None:
        self.rows: list[int] = []
        self.cols: list[int] = []
        self.vals: list[float] = []

    def add(self, r: int, c: int, v: float = 0.0) -> int:
        """Append one entry; returns its index in the value vector."""
        self.rows.append(r)
        self.cols.append(c)
        self.vals.append(v)
        return len(self.vals) - 1

    def finish(self, shape: tuple[int, int]) -> tuple[sp.csc_matrix, IntArray, FloatArray]:
        """``(CSC matrix, order, values)``: ``matrix.data == values[order]``."""
        rows = np.asarray(self.rows, dtype=np.intp)
        cols = np.asarray(self.cols, dtype=np.intp)
        order = np.lexsort((rows, cols))
        indptr = np.zeros(shape[1] + 1, dtype=np.intp)
        np.add.at(indptr, cols + 1, 1)
        indptr = np.cumsum(indptr)
        vals = np.asarray(self.vals, dtype=float)
        mat = sp.csc_matrix((vals[order], rows[order], indptr), shape=shape)
        return mat, order, vals


class RowKind(StrEnum):
    """What a row block is to the solve paths."""

    EQUALITY = "equality"
    """Initial state and dynamics: always active, the banded system's backbone."""
    BOUND = "bound"
    """A bound on one variable per row: may enter the banded system's active set."""
    SOFT = "soft"
    """A row with a slack: the banded and parametric paths take it as inactive."""
    SLACK = "slack"
    """The slacks' own bounds ``s >= 0``."""


@dataclass(frozen=True)
class Vars:
    """Column indices of the variables of a horizon of ``N`` stages."""

    N: int

    @property
    def nx(self) -> int:
        """Number of state variables, ``3 (N + 1)``."""
        return 3 * (self.N + 1)

    @property
    def iu(self) -> int:
        """First jerk."""
        return self.nx

    @property
    def isg(self) -> int:
        """First time-gap slack."""
        return self.nx + self.N

    @property
    def isv(self) -> int:
        """First set-speed slack."""
        return self.nx + 2 * self.N

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.nx + 3 * self.N

    def gap(self, k: int) -> int:
        """Column of ``gap_k``."""
        return 3 * k

    def v(self, k: int) -> int:
        """Column of ``v_k``."""
        return 3 * k + 1

    def a(self, k: int) -> int:
        """Column of ``a_k``."""
        return 3 * k + 2

    def u(self, k: int) -> int:
        """Column of ``u_k``."""
        return self.nx + k


# A block's rows: add(A, first row, vars, planned time gap) -> indices of step-dependent entries.
RowBuilder = Callable[[Triplets, int, Vars, float], list[int]]


def _init(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
    for i in range(3):
        A.add(r + i, i, 1.0)
    return []


def _dynamics(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
    # Stage k: gap+ = gap + dxl - (v h + a h^2/2 + u h^3/6), v+ = v + a h + u h^2/2, a+ = a + u h.
    # The h-dependent entries are returned, six per stage (see QpLayout.dyn_entries).
    h: list[int] = []
    for k in range(x.N):
        g0, v0, a0, g1, v1, a1, u = x.gap(k), x.v(k), x.a(k), x.gap(k + 1), x.v(k + 1), x.a(k + 1), x.u(k)
        A.add(r, g1, 1.0)
        A.add(r, g0, -1.0)
        h += [A.add(r, v0), A.add(r, a0), A.add(r, u)]
        A.add(r + 1, v1, 1.0)
        A.add(r + 1, v0, -1.0)
        h += [A.add(r + 1, a0), A.add(r + 1, u)]
        A.add(r + 2, a1, 1.0)
        A.add(r + 2, a0, -1.0)
        h += [A.add(r + 2, u)]
        r += 3
    return h


def _on_state(which: Callable[[Vars, int], int]) -> RowBuilder:
    def build(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
        for j, k in enumerate(range(1, x.N + 1)):
            A.add(r + j, which(x, k), 1.0)
        return []
    return build


def _on_jerk(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
    for k in range(x.N):
        A.add(r + k, x.u(k), 1.0)
    return []


def _time_gap(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
    for j, k in enumerate(range(1, x.N + 1)):
        A.add(r + j, x.gap(k), 1.0)
        A.add(r + j, x.v(k), -tg)
        A.add(r + j, x.isg + j, 1.0)
    return []


def _v_set(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
    for j, k in enumerate(range(1, x.N + 1)):
        A.add(r + j, x.v(k), 1.0)
        A.add(r + j, x.isv + j, -1.0)
    return []


def _slack(first: Callable[[Vars], int]) -> RowBuilder:
    def build(A: Triplets, r: int, x: Vars, tg: float) -> list[int]:
        for j in range(x.N):
            A.add(r + j, first(x) + j, 1.0)
        return []
    return build


@dataclass(frozen=True)
class BlockSpec:
    """How to build one row block (see :data:`ROW_BLOCKS`)."""

    name: str
    kind: RowKind
    per_stage: int
    """Rows per stage (3 for the state-defining rows, else 1)."""
    count: Callable[[int], int]
    """Number of rows for N stages."""
    build: RowBuilder
    lower: float
    """Default lower bound (written once; the per-step bounds overwrite it)."""
    upper: float
    """Default upper bound."""
    attach: str = ""
    """Bound blocks: ``"state"`` (row ``j`` bounds a variable of ``x_{j+1}``) or ``"input"`` (of ``u_j``)."""
    shift: bool = True
    """Whether the warm start moves this block by one stage (the initial state does not move)."""
    doc: str = ""


ROW_BLOCKS: tuple[BlockSpec, ...] = (
    BlockSpec("init", RowKind.EQUALITY, 3, lambda N: 3, _init, 0.0, 0.0, shift=False,
              doc="x_0 = (gap0, v0, a0), written every step"),
    BlockSpec("dynamics", RowKind.EQUALITY, 3, lambda N: 3 * N, _dynamics, 0.0, 0.0,
              doc="ZOH triple integrator; the gap rows' bounds are the leader's displacement per stage"),
    BlockSpec("accel", RowKind.BOUND, 1, lambda N: N, _on_state(Vars.a), 0.0, 0.0, attach="state",
              doc="a_min <= a_k <= a_max, relaxed to the reachable set when a_0 is outside"),
    BlockSpec("v_min", RowKind.BOUND, 1, lambda N: N, _on_state(Vars.v), 0.0, math.inf, attach="state",
              doc="v_k >= 0"),
    BlockSpec("jerk", RowKind.BOUND, 1, lambda N: N, _on_jerk, 0.0, 0.0, attach="input",
              doc="|u_k| <= jerk limit (a constant limit is written once)"),
    BlockSpec("time_gap", RowKind.SOFT, 1, lambda N: N, _time_gap, 0.0, math.inf,
              doc="gap_k - (time_gap + margin) v_k >= -s_k; lower 0 with a leader, -inf without"),
    BlockSpec("v_set", RowKind.SOFT, 1, lambda N: N, _v_set, -math.inf, 0.0,
              doc="v_k <= v_set + sigma_k (upper written with the set speed)"),
    BlockSpec("slack_tg", RowKind.SLACK, 1, lambda N: N, _slack(lambda x: x.isg), 0.0, math.inf, doc="s_k >= 0"),
    BlockSpec("slack_vs", RowKind.SLACK, 1, lambda N: N, _slack(lambda x: x.isv), 0.0, math.inf,
              doc="sigma_k >= 0"),
)
"""The QP's row blocks, in row order (kinds in the order equality, bound, soft, slack)."""

_KIND_ORDER = (RowKind.EQUALITY, RowKind.BOUND, RowKind.SOFT, RowKind.SLACK)


@dataclass(frozen=True)
class RowBlock:
    """One block of rows of the built QP.

    Attributes
    ----------
    name : str
        The block's name (:data:`ROW_BLOCKS`).
    kind : RowKind
        What it is to the solve paths.
    start, stop : int
        Its rows are ``start:stop``.
    per_stage : int
        Rows per stage.
    attach : str
        Bound blocks: ``"state"`` or ``"input"`` (see :class:`BlockSpec`).
    """

    name: str
    kind: RowKind
    start: int
    stop: int
    per_stage: int
    attach: str

    @property
    def rows(self) -> slice:
        """``slice(start, stop)``."""
        return slice(self.start, self.stop)

    @property
    def size(self) -> int:
        """Number of rows."""
        return self.stop - self.start


def _shift(block: int, start: int, count: int) -> IntArray:
    """Indices that advance ``count`` groups of ``block`` entries by one group (the last repeated)."""
    idx = np.arange(count)
    nxt = np.minimum(idx + 1, count - 1)
    return (start + (nxt[:, None] * block + np.arange(block)[None, :])).ravel()


class QpLayout:
    """Variables, row blocks and the fixed sparsity of P and A of a horizon of ``N`` stages.

    Parameters
    ----------
    N : int
        Stages.
    tg_plan : float
        Planned time gap of the time-gap rows (profile's plus the margin) [s].

    Attributes
    ----------
    N, n, m : int
        Stages, variables, rows.
    nx, iu, isg, isv : int
        Number of state variables; first jerk, time-gap slack, set-speed slack.
    blocks : dict of str to RowBlock
        The row blocks by name, in row order.
    A : scipy.sparse.csc_matrix
        Constraint matrix (its ``data`` is what the step last wrote).
    A_order, A_vals
        ``A.data = A_vals[A_order]``; ``A_vals[dyn_entries]`` are the h-dependent values.
    A_col : ndarray
        The column of each entry of ``A`` (CSC order).
    dyn_entries : ndarray, shape (N, 6)
        Value indices of ``h, h^2/2, h^3/6, -h, -h^2/2, -h`` per stage.
    P : scipy.sparse.csc_matrix
        Upper triangle of the cost's sparsity (values: :attr:`P_vals`).
    P_order, P_vals
        As for A.
    P_u, P_gg, P_gv, P_vv, P_aa, P_s : ndarray
        Value indices of the cost terms: jerks; (gap, gap), (gap, v), (v, v),
        (a, a) of stage ends 1..N; the slacks.
    perm_x, perm_y : ndarray
        One-stage shift of a primal and a dual on the uniform grid (the warm start).
    """

    def __init__(self, N: int, tg_plan: float) -> None:
        x = Vars(N)
        self.N = N
        self.nx, self.iu, self.isg, self.isv, self.n = x.nx, x.iu, x.isg, x.isv, x.n
        n = self.n
        # Cost (upper triangle). Per stage end k = 1..N: (g,g), (g,v), (v,v), (a,a).
        k1 = range(1, N + 1)
        Pt = Triplets()
        self.P_u = np.array([Pt.add(x.u(k), x.u(k)) for k in range(N)])
        self.P_gg = np.array([Pt.add(x.gap(k), x.gap(k)) for k in k1])
        self.P_gv = np.array([Pt.add(x.gap(k), x.v(k)) for k in k1])
        self.P_vv = np.array([Pt.add(x.v(k), x.v(k)) for k in k1])
        self.P_aa = np.array([Pt.add(x.a(k), x.a(k)) for k in k1])
        self.P_s = np.array([Pt.add(x.isg + j, x.isg + j) for j in range(2 * N)])
        self.P, self.P_order, self.P_vals = Pt.finish((n, n))

        At = Triplets()
        blocks: dict[str, RowBlock] = {}
        r = 0
        kinds = [_KIND_ORDER.index(spec.kind) for spec in ROW_BLOCKS]
        if kinds != sorted(kinds):  # pragma: no cover - structural invariant of ROW_BLOCKS
            raise AssertionError("ROW_BLOCKS must list equality, bound, soft, slack blocks in that order")
        dyn: list[int] = []
        for spec in ROW_BLOCKS:
            size = spec.count(N)
            entries = spec.build(At, r, x, tg_plan)
            if spec.name == "dynamics":
                dyn = entries
            blocks[spec.name] = RowBlock(spec.name, spec.kind, r, r + size, spec.per_stage, spec.attach)
            r += size
        self.m = r
        self.blocks = blocks
        self.specs = {spec.name: spec for spec in ROW_BLOCKS}
        self.A, self.A_order, self.A_vals = At.finish((r, n))
        self.A_col = np.repeat(np.arange(n), np.diff(self.A.indptr))
        self.dyn_entries = np.array(dyn, dtype=np.intp).reshape(N, 6)

        # One-stage shift of a plan on the uniform grid (every stage one dt): the warm start
        # of the next step is the last solution advanced by one stage (last stage repeated),
        # primal and dual. Without it each step starts from a plan one dt out of phase and
        # OSQP needs ~2x the iterations (measured on sine_leader).
        self.perm_x = np.concatenate([_shift(3, 0, N + 1), _shift(1, x.iu, N), _shift(1, x.isg, N),
                                      _shift(1, x.isv, N)])
        self.perm_y = np.concatenate([
            _shift(b.per_stage, b.start, b.size // b.per_stage) if self.specs[b.name].shift
            else np.arange(b.start, b.stop) for b in blocks.values()])
        if self.perm_x.size != n or self.perm_y.size != r:  # pragma: no cover - structural invariant
            raise AssertionError("QpLayout: the shift does not cover every variable and row")

    # ------------------------------------------------------------ row groups

    def rows(self, name: str) -> slice:
        """The rows of block ``name``."""
        return self.blocks[name].rows

    def kind_rows(self, kind: RowKind) -> slice:
        """The rows of every block of one kind (contiguous: blocks are ordered by kind)."""
        bl = [b for b in self.blocks.values() if b.kind == kind]
        return slice(bl[0].start, bl[-1].stop) if bl else slice(0, 0)

    @property
    def bound_blocks(self) -> tuple[RowBlock, ...]:
        """The bound blocks, in row order (the banded path's active set is ordered so)."""
        return tuple(b for b in self.blocks.values() if b.kind == RowKind.BOUND)

    @property
    def bound_rows(self) -> IntArray:
        """Every bound row, in block order."""
        return np.concatenate([np.arange(b.start, b.stop) for b in self.bound_blocks])

    @property
    def r_dyn(self) -> int:
        """First dynamics row."""
        return self.blocks["dynamics"].start

    @property
    def r_slack(self) -> int:
        """First slack-bound row."""
        return self.kind_rows(RowKind.SLACK).start

    def default_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds of every row as the blocks define them (the step writes the rest)."""
        lb, ub = np.zeros(self.m), np.zeros(self.m)
        for spec in ROW_BLOCKS:
            b = self.blocks[spec.name]
            lb[b.rows] = spec.lower
            ub[b.rows] = spec.upper
        return lb, ub

    def describe(self) -> list[tuple[str, str, int, int, str]]:
        """``(name, kind, start, stop, doc)`` of every row block."""
        return [(b.name, str(b.kind), b.start, b.stop, self.specs[b.name].doc) for b in self.blocks.values()]
