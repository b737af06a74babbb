"""Quasi-static pose of the capsule on the tissue: eq. (27), ``F_y = G`` and ``M = 0``.

"Analytical-G" solves both equations for ``(delta_max, gamma)``; "Analytical-T"
(the translation-only predecessor) holds ``gamma = 0`` and solves ``F_y = G``
alone.  :func:`follow` continues the solution along increasing ``x_c``: Newton
from the previous pose, and, where that branch ends (the capsule tips over the
fold, State B of Fig. 6) or Newton fails, a scan over ``gamma`` for the stable
roots of ``M(gamma)`` on the curve ``F_y = G``, taking the one nearest the old
branch.  A stable pose has ``dM/dgamma < 0`` along ``F_y = G`` (tilting the head
up makes the tissue push it down).  Nothing unconverged is returned silently:
every pose carries its residual and a ``converged`` flag.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._contact_kernel import _newton2, _solve_delta
from .contact import ContactModel

__all__ = ['Pose', 'EquilibriumSolver', 'EquilibriumError', 'Continuation']

GAMMA_SCAN = 0.7      # |gamma| range of the fallback scan [rad]
GAMMA_STEP = 0.005    # its step [rad]
#: a pose counts as converged when both residuals are below this: the surface
#: quadrature is accurate to ~1e-7 of G, so a tighter demand would chase its noise
ACCEPT = 1e-6
JUMP = 0.01           # a Newton answer moving gamma more than this from the predictor is checked


class EquilibriumError(RuntimeError):
    """No equilibrium pose could be found (e.g. the load exceeds what the tissue can carry)."""


@dataclass(frozen=True)
class Pose:
    x_c: float
    delta_max: float
    gamma: float
    F_x: float
    F_y: float
    M: float
    residual: float
    converged: bool
    jumped: bool = False


class EquilibriumSolver:
    """Solves eq. (27) for one parameter set; ``model`` is 'G' (with rotation) or 'T'."""

    def __init__(self, contact: ContactModel, G: float, model: str = 'G', tol: float = 1e-9,
                 max_iter: int = 40, reference: bool = False) -> None:
        """Args:
            contact: the contact model (geometry, tissue, folds).
            G: the load [N].
            model: 'G' or 'T'.
            tol: the residual Newton stops at.
            max_iter: Newton's most iterations.
            reference: the kernels as they were before the closed-form pitch column and the
                concavity-based contact edges (finite-difference pitch column, edges sampled on
                every panel): the reference the fast build is tested and benchmarked against.
        Raises:
            ValueError: an unknown model.
        """
        if model not in ('G', 'T'):
            raise ValueError(f"model must be 'G' or 'T', got {model!r}")
        self.reference = bool(reference)
        self.contact = contact
        self.G = float(G)
        self.model = model
        self.tol = tol
        self.max_iter = max_iter
        c = contact
        self._args = (c.R, c.L, c.E, c.H, c.fold_x, c.fold_h, c.fold_w, c.gl_x, c.gl_w, c.panel)
        self._flat_args = (c.R, c.L, c.E, c.H, np.zeros(0), np.zeros(0), np.zeros(0),
                           c.gl_x, c.gl_w, c.panel)
        self._flat: Pose | None = None

    # ------------------------------------------------------------------ single poses
    def flat(self) -> Pose:
        """The pose on flat tissue (no fold): gamma = 0, F_x = 0, F_y = G."""
        if self._flat is None:
            d, fx, fy, m, ok = _solve_delta(0.0, 0.0, 1e-5, self.G, *self._flat_args, self.tol,
                                            self.reference)
            if not ok:
                raise EquilibriumError(f'no penetration carries the load G = {self.G} N on flat tissue')
            self._flat = Pose(math.nan, d, 0.0, 0.0, fy, 0.0, abs(fy - self.G) / self.G, ok)
        return self._flat

    def solve_delta(self, x_c: float, gamma: float, guess: float) -> Pose:
        """delta_max giving F_y = G at fixed gamma (the Analytical-T problem when gamma = 0)."""
        d, fx, fy, m, ok = _solve_delta(x_c, gamma, guess, self.G, *self._args, self.tol, self.reference)
        res = abs(fy - self.G) / self.G
        return Pose(x_c, d, gamma, fx, fy, m, res, bool(res <= ACCEPT))

    def newton(self, x_c: float, delta: float, gamma: float) -> tuple[Pose, float]:
        """Newton on both equations from (delta, gamma); returns the pose and its stability slope."""
        d, g, fx, fy, m, res, stab, _ = _newton2(x_c, delta, gamma, self.G, *self._args,
                                                 self.tol, self.max_iter, self.reference)
        return Pose(x_c, d, g, fx, fy, m, res, bool(res <= ACCEPT)), stab

    def stable_poses(self, x_c: float, delta_guess: float) -> list[Pose]:
        """All stable poses at x_c: roots of M(gamma) on F_y = G with dM/dgamma < 0."""
        gammas = np.arange(-GAMMA_SCAN, GAMMA_SCAN + 0.5 * GAMMA_STEP, GAMMA_STEP)
        ms = np.empty_like(gammas)
        ds = np.empty_like(gammas)
        mid = len(gammas) // 2
        d = delta_guess
        for order in (range(mid, len(gammas)), range(mid - 1, -1, -1)):
            d = delta_guess
            for i in order:
                p = self.solve_delta(x_c, float(gammas[i]), d)
                d = p.delta_max
                ds[i] = d
                ms[i] = p.M
        out = []
        for i in range(len(gammas) - 1):
            if ms[i] > 0.0 >= ms[i + 1]:
                frac = ms[i] / (ms[i] - ms[i + 1])
                g = gammas[i] + frac * GAMMA_STEP
                pose, stab = self.newton(x_c, ds[i] + frac * (ds[i + 1] - ds[i]), float(g))
                if pose.converged and stab < 0.0:
                    out.append(pose)
        return out

    # ------------------------------------------------------------------ continuation
    def follow(self, xs: np.ndarray, footprint_hits_fold=None, fast: bool = True) -> list[Pose]:
        """Poses along increasing ``xs`` (forward travel), through the jumps.

        ``fast``: continue each branch with :class:`Continuation` (fewer evaluations of the
        wrench per node; the same equilibria to the solver's tolerance); False: the plain step
        at every node, the reference the fast one is tested against."""
        poses: list[Pose] = []
        prev: Pose | None = None
        prev2: Pose | None = None
        state = Continuation() if fast else None
        for x in np.asarray(xs, dtype=np.float64):
            x = float(x)
            if footprint_hits_fold is not None and not footprint_hits_fold(x):
                pose = self.flat_pose(x)
                poses.append(pose)
                prev2, prev = None, pose
                if state is not None:
                    state.reset()
                continue
            pose = self.next_pose(x, prev, prev2, state)
            poses.append(pose)
            prev2, prev = prev, pose
        return poses

    def flat_pose(self, x: float) -> Pose:
        """The flat-tissue pose placed at ``x`` (where no fold is under the capsule)."""
        flat = self.flat()
        return Pose(x, flat.delta_max, 0.0, 0.0, flat.F_y, 0.0, flat.residual, flat.converged)

    def next_pose(self, x: float, prev: Pose | None, prev2: Pose | None,
                  state: 'Continuation | None' = None) -> Pose:
        """The pose at ``x`` continued from the two previous ones (``prev`` None: from flat tissue).

        One step of :meth:`follow`; ``state`` carries the branch's poses between steps for the
        quadratic predictor (None: the plain step, a linear predictor from ``prev2`` and ``prev``)."""
        if prev is None:
            flat = self.flat()
            prev = Pose(x, flat.delta_max, 0.0, 0.0, flat.F_y, 0.0, 0.0, True)
        if self.model == 'T':
            return self.solve_delta(x, 0.0, prev.delta_max)
        return self._next_g(x, prev, prev2, state)

    def _next_g(self, x: float, prev: Pose, prev2: Pose | None, state: 'Continuation | None') -> Pose:
        d_guess, g_guess = prev.delta_max, prev.gamma
        if prev2 is not None and not prev.jumped:
            d_guess = 2 * prev.delta_max - prev2.delta_max
            g_guess = 2 * prev.gamma - prev2.gamma
        if state is not None:
            pose = state.try_step(self, x, prev, prev2)
            if pose is not None:
                return pose
        pose, stab = self.newton(x, d_guess, g_guess)
        if pose.converged and stab < 0.0 and abs(pose.gamma - g_guess) < JUMP:
            if state is not None:
                state.accepted(pose, stab)
            return pose
        if state is not None:
            state.reset()
        # the branch ended or Newton failed: take the stable pose nearest the old branch
        candidates = self.stable_poses(x, prev.delta_max)
        if not candidates:
            return Pose(x, pose.delta_max, pose.gamma, pose.F_x, pose.F_y, pose.M, pose.residual,
                        False, True)
        best = min(candidates, key=lambda p: abs(p.gamma - prev.gamma))
        jumped = abs(best.gamma - prev.gamma) > JUMP
        return Pose(best.x_c, best.delta_max, best.gamma, best.F_x, best.F_y, best.M,
                    best.residual, best.converged, jumped)


class Continuation:
    """What :meth:`EquilibriumSolver.next_pose` carries from node to node: the poses of the branch,
    for a cubic predictor through the last four (quadratic through three as a branch begins; the
    plain step extrapolates linearly from two).  With the closed-form Jacobian most nodes take one
    Newton step from it; at 20 jejunal folds a solve costs 2.00 evaluations of the wrench on
    average, 2.15 with the quadratic one (on the Table 1 fold the median residual of eq. (27) at
    the predicted pose is 1e-7 for the quadratic, 5e-9 for the cubic).

    A pose found so is the same equilibrium (the residual test of eq. (27) does not depend on the
    predictor), and the decision that the branch goes on is the plain step's (converged,
    ``dM/dgamma < 0`` on ``F_y = G``, gamma within JUMP of the linear predictor); anything else
    falls back to the plain step."""

    def __init__(self) -> None:
        self._last: tuple[Pose | None, Pose | None, Pose | None] = (None, None, None)
        self._on_branch = False

    def reset(self) -> None:
        """Forget the branch (flat tissue, a jump, a failed step)."""
        self._last = (None, None, None)
        self._on_branch = False

    def accepted(self, pose: Pose, stab: float) -> None:
        """The plain step continued the branch to ``pose``."""
        self._on_branch = True

    def try_step(self, solver: 'EquilibriumSolver', x: float, prev: Pose, prev2: Pose | None) -> Pose | None:
        """The next pose of the branch, or None (then the plain step decides)."""
        p0, p1, p2 = self._last
        ok = p2 is prev2 and prev2 is not None
        prev3 = p1 if ok else None   # the pose before prev2
        prev4 = p0 if ok else None
        self._last = (prev3, prev2, prev)
        if prev2 is None or prev3 is None or prev.jumped or prev2.jumped or not self._on_branch:
            return None
        if prev4 is not None and not prev3.jumped:
            d_guess = 4 * prev.delta_max - 6 * prev2.delta_max + 4 * prev3.delta_max - prev4.delta_max
            g_guess = 4 * prev.gamma - 6 * prev2.gamma + 4 * prev3.gamma - prev4.gamma
        else:
            d_guess = 3 * prev.delta_max - 3 * prev2.delta_max + prev3.delta_max
            g_guess = 3 * prev.gamma - 3 * prev2.gamma + prev3.gamma
        pose, stab = solver.newton(x, d_guess, g_guess)
        if pose.converged and stab < 0.0 and abs(pose.gamma - (2 * prev.gamma - prev2.gamma)) < JUMP:
            return pose
        self.reset()
        return None
