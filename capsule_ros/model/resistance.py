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

__all__ = ['ResistanceMap']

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


def build_map(params, model: str = 'G', step: float = DEFAULT_STEP,
              x_range: tuple[float, float] | None = None) -> ResistanceMap:
    """Tabulate the equilibrium of eq. (27) and the wrench of eqs. (25)-(26) against x_c.

    ``x_range`` defaults to :func:`influence_range`; positions whose footprint
    touches no fold take the flat-tissue pose without a solve.
    """
    from .contact import ContactModel
    from .equilibrium import EquilibriumSolver

    if any(f.h == 0.0 for f in params.folds):   # a fold of height 0 is flat tissue
        params = params.replace(folds=tuple(f for f in params.folds if f.h > 0.0))
    if not step > 0.0:
        raise ValueError(f'map step must be > 0, got {step!r}')
    solver = EquilibriumSolver(ContactModel(params), params.G, model=model)
    flat = solver.flat()
    flat_row = (0.0, flat.F_y, 0.0, flat.delta_max, 0.0)
    lo, hi = x_range if x_range is not None else influence_range(params)
    if hi <= lo:   # no folds: a two-node flat map
        return ResistanceMap.flat_map(params.G, flat.delta_max, model=model)
    n = int(math.ceil((hi - lo) / step)) + 1
    xs = lo + step * np.arange(n)
    reach = [(f.x_b - f.w - params.R, f.x_b + f.w + params.L + params.R) for f in params.folds]

    def hits(x: float) -> bool:
        return any(a <= x <= b for a, b in reach)

    poses = solver.follow(xs, hits)
    cols = {name: np.array([getattr(p, name) for p in poses]) for name in COLUMNS}
    residual = np.array([p.residual if p.converged else max(p.residual, 1.0) for p in poses])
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
