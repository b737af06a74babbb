"""Resistance map: the equilibrium wrench tabulated against the capsule position x_c.

The quasi-static balance of eq. (27) gives ``delta_max(x_c)`` and ``gamma(x_c)``,
and with them ``F_x(x_c)`` (eq. 25) -- the resistance the dynamics of eq. (31)
feels.  It is tabulated once per parameter set on a uniform grid of ``x_c``
(the paper's head-centre position) and read by linear interpolation; outside
the grid the capsule lies on flat tissue (``F_x = 0``, ``gamma = 0``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ['ResistanceMap', 'build_map', 'build_course_map', 'influence_range', 'fold_reach']

#: columns of a map, in the order of the CSV of ``capsule-ros force-curve``
COLUMNS = ('F_x', 'F_y', 'M', 'delta_max', 'gamma')


@dataclass(frozen=True, eq=False)
class ResistanceMap:
    """Uniform-grid table of the equilibrium wrench and pose against ``x_c``.

    ``x[i] = x0 + i * dx``.  Arrays are float64 and C-contiguous so that a
    compiled kernel can read them directly.  ``flat`` holds the values of the
    five columns on flat tissue, which apply outside the grid.
    """

    x0: float
    dx: float
    F_x: np.ndarray        #: horizontal contact force, eq. (25) [N] (negative = resisting)
    F_y: np.ndarray        #: vertical contact force, eq. (25) [N] (= G where converged)
    M: np.ndarray          #: torque about the centre of mass, eq. (26) [N m] (= 0 for model G)
    delta_max: np.ndarray  #: penetration of the tail-centre base [m]
    gamma: np.ndarray      #: pitch [rad], head up positive
    residual: np.ndarray   #: max(|F_y - G| / G, |M| / (G R)) of the solve at each node
    flat: tuple[float, float, float, float, float]
    model: str = 'G'       #: 'G' (with rotation) or 'T' (translation only)

    def __post_init__(self) -> None:
        n = len(self.F_x)
        for name in COLUMNS + ('residual',):
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,):
                raise ValueError(f'{name} must have shape ({n},), got {arr.shape}')
            object.__setattr__(self, name, arr)
        if n < 2 or not self.dx > 0.0:
            raise ValueError('a resistance map needs at least two nodes and dx > 0')
        grid = self.x0 + self.dx * np.arange(n)
        grid.flags.writeable = False
        object.__setattr__(self, '_grid', grid)   # read by every at(): computed once

    @property
    def x(self) -> np.ndarray:
        """Grid positions ``x_c`` [m] (read-only)."""
        return self._grid

    @property
    def x1(self) -> float:
        return self.x0 + self.dx * (len(self.F_x) - 1)

    def column(self, name: str) -> np.ndarray:
        return getattr(self, name)

    def at(self, x_c, name: str = 'F_x'):
        """Linear interpolation of column ``name`` at ``x_c`` (scalar or array)."""
        col = getattr(self, name)
        flat_value = self.flat[COLUMNS.index(name)]
        return np.interp(x_c, self.x, col, left=flat_value, right=flat_value)

    def sample(self, x_c) -> dict[str, np.ndarray]:
        """All five columns at ``x_c``."""
        return {name: self.at(x_c, name) for name in COLUMNS}

    @classmethod
    def flat_map(cls, G: float, delta0: float, x0: float = 0.0, x1: float = 1.0,
                 n: int = 2, model: str = 'G') -> 'ResistanceMap':
        """A map of flat tissue (no fold): F_x = 0, F_y = G, M = 0, gamma = 0."""
        z = np.zeros(n)
        return cls(x0=x0, dx=(x1 - x0) / (n - 1), F_x=z, F_y=z + G, M=z, delta_max=z + delta0,
                   gamma=z, residual=z, flat=(0.0, G, 0.0, delta0, 0.0), model=model)


#: default grid step of a map [m]: 10 um, far below the fold and capsule scales (mm)
DEFAULT_STEP = 1e-5
#: the residual of eq. (27) below which a tabulated pose is an equilibrium
CONVERGED_RESIDUAL = 1e-6
#: a map with more positions than this fraction without an equilibrium is refused: the dynamics
#: would run on forces that balance nothing (seen for folds far steeper than the paper's, e.g.
#: h = 0.8 R over w = 0.01 R, where the capsule pitches beyond ~60 degrees); isolated misses
#: below it are left to the interpolation
MAX_UNCONVERGED = 0.02


def influence_range(params, margin: float = 0.2e-3) -> tuple[float, float]:
    """x_c span over which some fold lies under the capsule's footprint.

    The footprint of a capsule with head centre x_c lies within
    ``[x_c - L - R, x_c + R]`` at any pitch; a fold covers ``[x_b - w, x_b + w]``.
    """
    if not params.folds:
        return 0.0, 0.0
    lo = min(f.x_b - f.w for f in params.folds) - params.R - margin
    hi = max(f.x_b + f.w for f in params.folds) + params.L + params.R + margin
    return lo, hi


def fold_reach(params, fold) -> tuple[float, float]:
    """The x_c span over which ``fold`` lies under the capsule's footprint (both ends included)."""
    return fold.x_b - fold.w - params.R, fold.x_b + fold.w + params.L + params.R


def build_map(params, model: str = 'G', step: float = DEFAULT_STEP,
              x_range: tuple[float, float] | None = None, fast: bool = True) -> ResistanceMap:
    """Tabulate the equilibrium of eq. (27) and the wrench of eqs. (25)-(26) against x_c.

    ``x_range`` defaults to :func:`influence_range`; positions whose footprint
    touches no fold take the flat-tissue pose without a solve.  ``fast``: the continuation of
    :class:`~capsule_ros.model.equilibrium.Continuation` and the kernels' closed-form pitch column
    and contact-edge search (False: the plain step at every node and the ``reference`` kernels
    of :class:`~capsule_ros.model.equilibrium.EquilibriumSolver` -- the build before either, the
    reference the fast one is tested against).
    """
    from .contact import ContactModel
    from .equilibrium import EquilibriumSolver

    if any(f.h == 0.0 for f in params.folds):   # a fold of height 0 is flat tissue
        params = params.replace(folds=tuple(f for f in params.folds if f.h > 0.0))
    if not step > 0.0:
        raise ValueError(f'map step must be > 0, got {step!r}')
    solver = EquilibriumSolver(ContactModel(params), params.G, model=model, reference=not fast)
    flat = solver.flat()
    flat_row = (0.0, flat.F_y, 0.0, flat.delta_max, 0.0)
    lo, hi = x_range if x_range is not None else influence_range(params)
    if hi <= lo:   # no folds: a two-node flat map
        return ResistanceMap.flat_map(params.G, flat.delta_max, model=model)
    n = int(math.ceil((hi - lo) / step)) + 1
    xs = lo + step * np.arange(n)
    reach = [fold_reach(params, f) for f in params.folds]

    def hits(x: float) -> bool:
        return any(a <= x <= b for a, b in reach)

    poses = solver.follow(xs, hits, fast=fast)
    cols = {name: np.array([getattr(p, name) for p in poses]) for name in COLUMNS}
    residual = np.array([p.residual if p.converged else max(p.residual, 1.0) for p in poses])
    _refuse_unconverged(params, xs, residual)
    return ResistanceMap(x0=float(lo), dx=float(step), residual=residual, flat=flat_row,
                         model=model, **cols)


#: a pose continued over a course agrees with the one-fold map's pose when gamma and delta_max
#: differ by less than these (the scatter of two Newton solves of one equilibrium from different
#: predictors, to the solver's tolerance, is ~1e-9 rad and ~1e-11 m); then the course follows
#: that map
SYNC_GAMMA = 1e-8
SYNC_DELTA = 5e-11
#: consecutive agreeing nodes before the course follows a one-fold map
SYNC_NODES = 2


def build_course_map(params, model: str = 'G', step: float = DEFAULT_STEP, fold_map=None,
                     fast: bool = True) -> ResistanceMap:
    """The map of :func:`build_map` for any number of folds, built fold by fold.

    The grid and the continuation are :func:`build_map`'s; what changes is how much is solved.
    At a node ``x_c`` only the folds whose reach (:func:`fold_reach`) holds ``x_c`` can touch the
    capsule, so eq. (27) is solved with those alone (the wrench is the same: a fold outside the
    footprint adds nothing and cuts no quadrature panel inside it).  Where one fold alone is
    under the capsule and the continuation is on the branch of that fold's own one-fold map
    (``fold_map``), the course takes that map's rows: the continuation entering the fold from
    flat tissue is the one-fold map's; after a stretch with two folds under the capsule it
    follows the fold alone until its poses agree with the one-fold map's at
    :data:`SYNC_NODES` consecutive nodes (:data:`SYNC_GAMMA`, :data:`SYNC_DELTA`).  So a shape
    met several times is solved once (``fold_map`` shares and caches it), and only the rest --
    the folds of a shape met once, the stretches with two folds under the capsule -- here.

    Args:
        params: the parameters (any number of folds).
        model: 'G' or 'T'.
        step: the grid step [m].
        fold_map: ``fold_map(fold) -> (ResistanceMap, shift) | None``: the one-fold map of
            ``fold`` on this tissue and capsule, in a frame shifted by ``shift`` [m] (its node x
            is the course's x - shift), or None where solving the fold's nodes here is cheaper
            (a shape met once, not cached); None: every node is solved here.  A map whose nodes
            do not fall on the course's grid is not used (those nodes are solved).
        fast: as in :func:`build_map`.
    Returns:
        The map, node for node :func:`build_map`'s to the solver's tolerance.
    Raises:
        ParameterError: too much of the map has no equilibrium (as :func:`build_map`).
    """
    from .contact import ContactModel
    from .equilibrium import JUMP, Continuation, EquilibriumSolver, Pose

    if any(f.h == 0.0 for f in params.folds):   # a fold of height 0 is flat tissue
        params = params.replace(folds=tuple(f for f in params.folds if f.h > 0.0))
    if not step > 0.0:
        raise ValueError(f'map step must be > 0, got {step!r}')
    folds = params.folds
    solvers: dict[tuple[int, ...], EquilibriumSolver] = {}

    def solver_of(active: tuple[int, ...]) -> EquilibriumSolver:
        if active not in solvers:
            sub = params.replace(folds=tuple(folds[k] for k in active))
            solvers[active] = EquilibriumSolver(ContactModel(sub), params.G, model=model,
                                                reference=not fast)
        return solvers[active]

    flat_solver = solver_of(())
    flat = flat_solver.flat()
    flat_row = (0.0, flat.F_y, 0.0, flat.delta_max, 0.0)
    lo, hi = influence_range(params)
    if hi <= lo:
        return ResistanceMap.flat_map(params.G, flat.delta_max, model=model)
    n = int(math.ceil((hi - lo) / step)) + 1
    xs = lo + step * np.arange(n)
    cols = {name: np.full(n, value, dtype=np.float64) for name, value in zip(COLUMNS, flat_row)}
    residual = np.full(n, flat.residual if flat.converged else max(flat.residual, 1.0))
    # nodes i0[k] .. i1[k] are in fold k's reach (a <= x <= b, as build_map's hits)
    reach = np.array([fold_reach(params, f) for f in folds])
    i0 = np.searchsorted(xs, reach[:, 0], side='left')
    i1 = np.searchsorted(xs, reach[:, 1], side='right') - 1
    lo_i, hi_i = [int(v) for v in i0], [int(v) for v in i1]   # plain ints: compared at every node
    maps: dict[int, tuple[ResistanceMap, int] | None] = {}

    def one_fold(k: int) -> tuple[ResistanceMap, int] | None:
        """Fold k's one-fold map and the offset j - i of its node j at course node i (or None)."""
        if k not in maps:
            got = fold_map(folds[k]) if fold_map is not None else None
            maps[k] = None
            if got is not None:
                rmap, shift = got
                off = (rmap.x0 + shift - lo) / step
                if rmap.dx == step and rmap.model == model and abs(off - round(off)) < 1e-6:
                    maps[k] = (rmap, -int(round(off)))
        return maps[k]

    def row_pose(x: float, rmap: ResistanceMap, j: int) -> Pose:
        """Row j of a one-fold map as the continuation's pose at x (a jump: gamma moved > JUMP)."""
        g = float(rmap.gamma[j])
        jumped = j > 0 and abs(g - float(rmap.gamma[j - 1])) > JUMP
        res = float(rmap.residual[j])
        return Pose(x, float(rmap.delta_max[j]), g, float(rmap.F_x[j]), float(rmap.F_y[j]),
                    float(rmap.M[j]), res, res <= CONVERGED_RESIDUAL, jumped)

    k = 0
    while k < len(folds):
        # a cluster: folds whose reaches chain (some node in two reaches at once)
        last = k
        end = int(i1[k])
        while last + 1 < len(folds) and i0[last + 1] <= end:
            last += 1
            end = max(end, int(i1[last]))
        start = int(i0[k])
        prev: Pose | None = flat_solver.flat_pose(float(xs[start - 1])) if start > 0 else None
        prev2: Pose | None = None
        state = Continuation() if fast else None
        following, agree = -1, 0
        i = start - 1
        while i < end:
            i += 1
            active = tuple(q for q in range(k, last + 1) if lo_i[q] <= i <= hi_i[q])
            one = one_fold(active[0]) if len(active) == 1 else None
            if one is not None and following == active[0] and 0 <= i + one[1] < len(one[0].F_x):
                # the one-fold map's rows, up to where another fold's reach begins, fold q's
                # ends or the map ends (as node by node: the last two rows are the poses after)
                rmap, off = one
                q = active[0]
                e = min(hi_i[q], len(rmap.F_x) - 1 - off)
                for r in range(k, last + 1):
                    if r != q and lo_i[r] > i:
                        e = min(e, lo_i[r] - 1)
                for name in COLUMNS:
                    cols[name][i:e + 1] = getattr(rmap, name)[i + off:e + off + 1]
                residual[i:e + 1] = rmap.residual[i + off:e + off + 1]
                if e > i:
                    prev = row_pose(float(xs[e - 1]), rmap, e - 1 + off)
                prev2, prev = prev, row_pose(float(xs[e]), rmap, e + off)
                i = e
                continue
            if not active:   # cannot happen inside a cluster; kept for safety
                pose = flat_solver.flat_pose(float(xs[i]))
                prev2, prev = None, pose
                if state is not None:
                    state.reset()
                continue
            pose = solver_of(active).next_pose(float(xs[i]), prev, prev2, state)
            for name in COLUMNS:
                cols[name][i] = getattr(pose, name)
            residual[i] = pose.residual if pose.converged else max(pose.residual, 1.0)
            prev2, prev = prev, pose
            following, agree = -1, (agree if one is not None else 0)
            if one is not None:
                rmap, off = one
                j = i + off
                if 0 <= j < len(rmap.F_x) and abs(pose.gamma - rmap.gamma[j]) <= SYNC_GAMMA and \
                        abs(pose.delta_max - rmap.delta_max[j]) <= SYNC_DELTA:
                    agree += 1
                    if agree >= SYNC_NODES:
                        following = active[0]
                else:
                    agree = 0
        k = last + 1
        maps.clear()   # the cluster's one-fold maps are done with: memory stays one cluster's worth
    _refuse_unconverged(params, xs, residual)
    return ResistanceMap(x0=float(lo), dx=float(step), residual=residual, flat=flat_row,
                         model=model, **cols)


def _refuse_unconverged(params, xs: np.ndarray, residual: np.ndarray) -> None:
    """ParameterError naming the positions and the fold where eq. (27) has no solution, if more
    than :data:`MAX_UNCONVERGED` of the map has none."""
    bad = residual > CONVERGED_RESIDUAL
    if bad.mean() <= MAX_UNCONVERGED:
        return
    from .params import ParameterError
    a, b = float(xs[bad].min()), float(xs[bad].max())
    mid = 0.5 * (a + b)
    k, fold = min(enumerate(params.folds), key=lambda kf: abs(kf[1].x_b - mid))
    raise ParameterError(
        f'no equilibrium of eq. (27) at {bad.mean():.1%} of the map (x_c in [{a:.6g}, {b:.6g}] m), '
        f'near fold {k} (folds.height {fold.h:.6g} m, folds.half_width {fold.w:.6g} m) with capsule.radius '
        f'{params.R:.6g} m and capsule.length {params.L:.6g} m: the fold is too steep for this capsule '
        f'(lower it or widen it)')
