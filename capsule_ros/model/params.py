"""Model parameters (paper Table 1), in SI units, with validation.

The paper works in mm, mN, g and kPa; everything here is SI (m, N, kg, Pa, s),
converted once, in :data:`TABLE1`.  Parameters are flat dotted names, the
same names the ROS nodes declare (``capsule.radius``, ``folds.height`` ...),
so one parameters file feeds the command line and the nodes alike.
"""
from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

__all__ = [
    'Fold', 'CapsuleParams', 'ParameterError', 'PARAMETER_SPECS',
    'ParamSpec', 'TABLE1',
]


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, out of range or inconsistent."""


_SHOW = reprlib.Repr()
_SHOW.maxstring = _SHOW.maxother = 60
_SHOW.maxlist = _SHOW.maxtuple = 6


def show(value: Any) -> str:
    """A short ``repr`` for a message: a hostile value (a huge list, a long string) stays one line."""
    return _SHOW.repr(value)


def number(name: str, value: Any) -> float:
    """``value`` as a finite float, else :class:`ParameterError` naming ``name``.

    Refuses bools and non-numbers, non-finite values and integers too large for a float
    (``float(10**400)`` raises ``OverflowError``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'{name} must be a number, got {show(value)}')
    try:
        value = float(value)
    except OverflowError:
        raise ParameterError(f'{name} = {show(value)} is out of range (too large for a float)') from None
    if not math.isfinite(value):
        raise ParameterError(f'{name} must be finite, got {value!r}')
    return value


@dataclass(frozen=True)
class Fold:
    """One circular/haustral fold, eq. (1): ``f = h cos(pi (x - x_b) / (2 w))``."""

    x_b: float  #: centre position [m]
    h: float    #: height [m]
    w: float    #: half-width [m]

    def __post_init__(self) -> None:
        for attr, name in (('x_b', 'folds.position'), ('h', 'folds.height'), ('w', 'folds.half_width')):
            object.__setattr__(self, attr, number(name, getattr(self, attr)))
        if self.h < 0.0:
            raise ParameterError(f'folds.height must be >= 0, got {self.h!r}')
        if not 0.0 < self.w <= MAX_HALF_WIDTH:
            raise ParameterError(f'folds.half_width must be in (0, {MAX_HALF_WIDTH}] m, got {self.w!r}')
        if abs(self.x_b) > 10.0:
            raise ParameterError(f'folds.position must be within 10 m of the origin, got {self.x_b!r}')


@dataclass(frozen=True)
class ParamSpec:
    """Name, attribute, range and meaning of one scalar parameter."""

    name: str
    attr: str
    default: float
    lo: float
    hi: float
    lo_open: bool
    unit: str
    doc: str

    def check(self, value: Any) -> float:
        value = number(self.name, value)
        if value < self.lo or (self.lo_open and value == self.lo) or value > self.hi:
            bracket = '(' if self.lo_open else '['
            raise ParameterError(
                f'{self.name} = {value!r} is out of range {bracket}{self.lo}, {self.hi}] {self.unit}')
        return value


_INF = math.inf

#: Table 1 of the paper, converted to SI.  (name, attribute, default, lo, hi, lo_open, unit, doc)
PARAMETER_SPECS: tuple[ParamSpec, ...] = tuple(ParamSpec(*row) for row in (
    # The ranges are what the model can compute with, not only what is physical: below a
    # 0.1 mm capsule, a 1 mg mass, a 10 um tissue or 1 kPa the equilibrium of eq. (27) and the
    # time scales of eqs. (29)-(31) leave floating point (the step size underflows, the map fails).
    ('capsule.radius', 'R', 5.50e-3, 1e-4, 0.1, False, 'm', 'capsule radius R'),
    ('capsule.length', 'L', 15e-3, 0.0, 1.0, True, 'm', 'length L of the cylindrical body'),
    ('capsule.inner_mass', 'm_m', 1.8e-3, 1e-6, 10.0, False, 'kg', 'inner (driven) mass m_m'),
    ('capsule.shell_mass', 'm_c', 1.67e-3, 1e-6, 10.0, False, 'kg', 'capsule shell mass m_c'),
    ('spring.stiffness', 'k', 62.0, 0.0, 1e9, False, 'N/m', 'primary spring stiffness k'),
    ('spring.damping', 'c', 0.0156, 0.0, 1e6, False, 'N s/m', 'primary damping c'),
    ('spring.front_stiffness', 'k1', 27900.0, 0.0, 1e9, False, 'N/m', 'front impact spring k1'),
    ('spring.rear_stiffness', 'k2', 53500.0, 0.0, 1e9, False, 'N/m', 'rear impact spring k2'),
    ('spring.front_gap', 'g1', 1.6e-3, 0.0, 1.0, False, 'm', 'front gap g1'),
    ('spring.rear_gap', 'g2', 0.0, 0.0, 1.0, False, 'm', 'rear gap g2'),
    ('tissue.young_modulus', 'E', 100e3, 1e3, 1e12, False, 'Pa', "tissue Young's modulus E"),
    ('tissue.thickness', 'H', 0.69e-3, 1e-5, 1.0, False, 'm', 'tissue thickness H'),
    ('tissue.friction', 'mu', 0.2105, 0.0, 10.0, False, '-', 'Coulomb friction coefficient mu'),
    ('gravity', 'gravity', 9.81, 1e-2, 1e3, False, 'm/s^2', 'gravitational acceleration g'),
    ('weight', 'weight', 0.0, 0.0, 1e6, False, 'N',
     'normal load G; 0 means G = (m_m + m_c) g (Fig. 6 sets G = 33.96 mN)'),
))
#: the smallest normal load G the equilibrium of eq. (27) is solved for [N]
MIN_LOAD = 1e-6
#: the longest x_c span, summed over the folds, over which the resistance map solves eq. (27) [m]:
#: a fold is under the capsule for 2 w + L + 2 R of travel, solved every 10 um (the default map
#: step), ~0.5 ms per solve, so 2 m is 2e5 solves, a minute or two of start-up.  Table 1: 29 mm
MAX_CONTACT_SPAN = 2.0
#: the shortest time scale of eqs. (29)-(31) accepted [s] (:meth:`CapsuleParams.fastest_time_scale`):
#: the explicit integrator needs ~0.3 / tau steps per simulated second (measured: 1e8 steps/s at
#: tau = 3 ns, ~10 s of computing per simulated second).  Table 1 has tau = 1e-4 s.
MIN_TIME_SCALE = 1e-6
#: widest fold accepted [m] (intestinal folds are mm wide; the map spans the fold at 10 um steps)
MAX_HALF_WIDTH = 0.05
_SPEC_BY_NAME = {s.name: s for s in PARAMETER_SPECS}
#: the most folds that fit in MAX_CONTACT_SPAN (each spans at least 2 R of the smallest capsule)
MAX_FOLDS = int(MAX_CONTACT_SPAN / (2.0 * _SPEC_BY_NAME['capsule.radius'].lo))

#: Table 1 fold (x_b = 12.66 mm, h = 1.67 mm, w = 1.665 mm).
DEFAULT_FOLD = Fold(12.66e-3, 1.67e-3, 1.665e-3)
FOLD_KEYS = ('folds.position', 'folds.height', 'folds.half_width')


@dataclass(frozen=True)
class CapsuleParams:
    """Physical parameters of capsule, springs and intestine (SI units)."""

    R: float = 5.50e-3
    L: float = 15e-3
    m_m: float = 1.8e-3
    m_c: float = 1.67e-3
    k: float = 62.0
    c: float = 0.0156
    k1: float = 27900.0
    k2: float = 53500.0
    g1: float = 1.6e-3
    g2: float = 0.0
    E: float = 100e3
    H: float = 0.69e-3
    mu: float = 0.2105
    gravity: float = 9.81
    weight: float = 0.0
    folds: tuple[Fold, ...] = field(default=(DEFAULT_FOLD,))

    def __post_init__(self) -> None:
        for spec in PARAMETER_SPECS:
            spec.check(getattr(self, spec.attr))
        if not isinstance(self.folds, (tuple, list)):
            raise ParameterError(f'folds must be a tuple of Fold objects, got {show(self.folds)}')
        object.__setattr__(self, 'folds', tuple(self.folds))
        for f in self.folds:
            if not isinstance(f, Fold):
                raise ParameterError(f'folds must hold Fold objects, got {show(f)}')
        ordered = sorted(self.folds, key=lambda f: f.x_b)
        for a, b in zip(ordered, ordered[1:]):
            if b.x_b - b.w < a.x_b + a.w:
                raise ParameterError(
                    f'folds at {a.x_b!r} m and {b.x_b!r} m overlap: a fold must end '
                    'before the next one begins')
        object.__setattr__(self, 'folds', tuple(ordered))
        for f in ordered:
            # the contact model integrates the capsule's lower surface (eqs. 3-13): a fold higher
            # than the radius would touch the capsule above its axis, outside the model
            if f.h > self.R:
                raise ParameterError(f'folds.height = {f.h!r} m is higher than the capsule radius '
                                     f'R = {self.R!r} m: outside the contact model (eqs. 3-13)')
        span = sum(2.0 * f.w + self.L + 2.0 * self.R for f in ordered if f.h > 0.0)
        if span > MAX_CONTACT_SPAN:
            raise ParameterError(
                f'folds: {len(ordered)} folds under a capsule of L + 2 R = {self.L + 2 * self.R:.3g} m '
                f'make a contact span of {span:.3g} m, more than {MAX_CONTACT_SPAN:g} m to tabulate '
                '(the resistance map solves eq. (27) every 10 um of it)')
        if self.G < MIN_LOAD:
            raise ParameterError(f'the normal load G = {self.G!r} N (weight, or (m_m + m_c) g) is below '
                                 f'{MIN_LOAD} N: no equilibrium of eq. (27) to solve for')
        tau, what = self.fastest_time_scale()
        if tau < MIN_TIME_SCALE:
            raise ParameterError(
                f'{what} = {tau:.3g} s is shorter than {MIN_TIME_SCALE:g} s: the integrator of eqs. '
                '(29)-(31) would need more than ~3e5 steps per simulated second (softer springs, '
                'lower damping or larger masses)')

    def fastest_time_scale(self) -> tuple[float, str]:
        """The shortest time scale of the relative motion of eqs. (29)-(31) [s], and its name.

        With the reduced mass ``m = m_m m_c / (m_m + m_c)``: the damping time ``m / c`` and
        ``sqrt(m / (k + k1 + k2))`` (1 / the angular frequency with every spring engaged).
        The explicit integrator's step is bounded by it, whatever the tolerance."""
        m = self.m_m * self.m_c / (self.m_m + self.m_c)
        stiff = self.k + self.k1 + self.k2
        out = [(math.inf, '')]
        if self.c > 0.0:
            out.append((m / self.c, 'the damping time m / spring.damping (m = the reduced mass of '
                        'capsule.inner_mass and capsule.shell_mass)'))
        if stiff > 0.0:
            out.append((math.sqrt(m / stiff), 'the spring time sqrt(m / (spring.stiffness + '
                        'spring.front_stiffness + spring.rear_stiffness)) (m = the reduced mass of '
                        'capsule.inner_mass and capsule.shell_mass)'))
        return min(out)

    @property
    def G(self) -> float:
        """Normal load on the tissue [N]: ``weight`` if set, else (m_m + m_c) g."""
        return self.weight if self.weight > 0.0 else (self.m_m + self.m_c) * self.gravity

    def replace(self, **changes: Any) -> 'CapsuleParams':
        return replace(self, **changes)

    # --- flat dotted names (ROS parameters, YAML files, --set NAME=VALUE) ----------
    def to_flat(self) -> dict[str, Any]:
        out: dict[str, Any] = {s.name: float(getattr(self, s.attr)) for s in PARAMETER_SPECS}
        out['folds.position'] = [f.x_b for f in self.folds]
        out['folds.height'] = [f.h for f in self.folds]
        out['folds.half_width'] = [f.w for f in self.folds]
        return out

    @classmethod
    def from_flat(cls, values: Mapping[str, Any], *, strict: bool = False) -> 'CapsuleParams':
        """Build from dotted names; missing names take Table 1 defaults.

        With ``strict`` every scalar name must be present.  Unknown names are
        ignored here (a node's file also holds its own settings); see
        :func:`unknown_names`.
        """
        kwargs: dict[str, Any] = {}
        for spec in PARAMETER_SPECS:
            if spec.name in values:
                kwargs[spec.attr] = spec.check(values[spec.name])
            elif strict:
                raise ParameterError(f'missing parameter {spec.name} ({spec.doc}, {spec.unit})')
        present = [k for k in FOLD_KEYS if k in values]
        if present:
            if len(present) != 3:
                missing = sorted(set(FOLD_KEYS) - set(present))
                raise ParameterError(
                    f'folds need all of {", ".join(FOLD_KEYS)}; missing {", ".join(missing)}')
            cols = []
            for key in FOLD_KEYS:
                col = values[key]
                if isinstance(col, (int, float)) and not isinstance(col, bool):
                    col = [col]
                if not isinstance(col, (list, tuple)):
                    raise ParameterError(f'{key} must be a list of numbers, got {show(col)}')
                cols.append([number(key, v) for v in col])
            if len({len(c) for c in cols}) != 1:
                raise ParameterError(
                    'folds.position, folds.height and folds.half_width must have the same '
                    f'length, got {[len(c) for c in cols]}')
            if len(cols[0]) > MAX_FOLDS:   # before building them: a hostile list can be huge
                raise ParameterError(f'folds: {len(cols[0])} folds, more than the {MAX_FOLDS} that fit '
                                     f'in the contact span of {MAX_CONTACT_SPAN:g} m')
            kwargs['folds'] = tuple(Fold(x, h, w) for x, h, w in zip(*cols))
        elif strict:
            raise ParameterError('missing parameters folds.position/height/half_width')
        return cls(**kwargs)


def unknown_names(values: Mapping[str, Any], extra: set[str] | frozenset[str] = frozenset()) -> list[str]:
    """Names in ``values`` that are neither model parameters nor in ``extra``."""
    known = set(_SPEC_BY_NAME) | set(FOLD_KEYS) | set(extra)
    return sorted(k for k in values if k not in known)


def spec(name: str) -> ParamSpec:
    """The :class:`ParamSpec` of a scalar parameter name."""
    return _SPEC_BY_NAME[name]


TABLE1 = CapsuleParams()

