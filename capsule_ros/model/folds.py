"""When a fold counts as crossed: the one rule, next to the geometry of eqs. (1)-(3).

A fold of eq. (1), ``f(x) = h cos(pi (x - x_b) / (2 w))``, rises from the tissue
only on ``x_b - w <= x <= x_b + w``.  The capsule is a cylinder of length ``L``
between two hemispheres of radius ``R``; ``x_c`` (the paper's capsule
position) is the centre of the head sphere, so the rearmost point of the tail
is ``x_c - L cos(gamma) - R`` (the lower bound of the tail integrals, eq. 14).

A fold is *crossed* once the tail tip has passed its far edge on level
tissue::

    x_c - L - R > x_b + w        i.e.   x_c > crossed_position(params, fold)

Past that point no part of the capsule lies over the fold's support, whatever the
pitch and the penetration (``L cos(gamma) <= L`` only moves the tail tip further
ahead), so the fold's resistance (Fig. 6, Stage 6) is over and the capsule lies on
flat tissue again (State C of Fig. 6c).  It is a sufficient condition: the tail
sphere's lower surface leaves the fold's flank somewhat earlier (for Table 1 about
R/2 = 3 mm of ``x_c`` before, depending on the penetration) -- but a position-only
rule that holds for any pose and contact model must use the support, and a capsule
that the rear impacts push back onto the fold is never counted as across.  The
inequality is strict: a tail tip exactly at ``x_b + w`` still rests on the fold's
edge.  Every user of the rule -- the Sec. 3.3 continuation, ``capsule-ros simulate``,
the recording summaries -- calls these functions.
"""
from __future__ import annotations

from .params import CapsuleParams, Fold, ParameterError

__all__ = ['crossing_position', 'crossed_position', 'fold_crossed', 'folds_crossed', 'next_fold']


def crossing_position(fold: Fold, L: float, R: float) -> float:
    """``x_c`` [m] beyond which ``fold`` counts as crossed by a capsule of length ``L``, radius ``R``."""
    return fold.x_b + fold.w + L + R


def crossed_position(params: CapsuleParams, fold: Fold) -> float:
    """``x_c`` [m] beyond which ``fold`` counts as crossed: ``x_b + w + L + R``."""
    return crossing_position(fold, params.L, params.R)


def fold_crossed(params: CapsuleParams, fold: Fold, x_c: float) -> bool:
    """True when the capsule with head centre at ``x_c`` has crossed ``fold``."""
    return x_c > crossed_position(params, fold)


def folds_crossed(params: CapsuleParams, x_c: float) -> tuple[Fold, ...]:
    """The folds of ``params`` crossed by a capsule with head centre at ``x_c``."""
    return tuple(f for f in params.folds if fold_crossed(params, f, x_c))


def next_fold(params: CapsuleParams, x_c: float) -> Fold:
    """The first fold (in the order of ``params.folds``) not yet crossed at ``x_c``.

    This is the *studied fold* of a Sec. 3.3 continuation started at ``x_c``.
    Raises :class:`ParameterError` when every fold is already behind the capsule.
    """
    for f in params.folds:
        if not fold_crossed(params, f, x_c):
            return f
    raise ParameterError(f'no fold ahead of the capsule at x_c = {x_c!r} m')
