"""Analysis of a recording of the capsule_ros nodes (MCAP), without ROS.

Two layers:

* pure functions on arrays (testable without any file): :func:`first_touch`,
  :func:`fold_crossings`, :func:`excitation_from_edges`, :func:`poincare_section`,
  :func:`period_class`, :func:`analyze_series`;
* :func:`load_recording`, which reads the topics the nodes publish with the
  crash-tolerant reader of :mod:`capsule_ros.bag.reader` into arrays.

Times are simulation time: the ``header.stamp`` of ``capsule/state`` and of
``coil/force`` (the recorder's log times are wall-clock receive times).

The fold list, ``L`` and ``R`` come from the simulator's parameters when the
recording holds them (``/parameter_events`` messages of ``capsule_simulator``:
its declarations at start-up and any later change, the last value wins), else
from a parameters file.

Steady state and period class ``P-l-m-n`` (Sec. 3.3): the excitation's period
starts are the rising edges of ``coil/force``; the Poincare section samples
``(x_r, v_r)`` at those instants.  Over the last ``steady_periods`` complete
periods the smallest ``l`` for which the section repeats after ``l`` periods
(within ``rtol`` of the ranges of ``x_r`` and ``v_r``) *and* every block of
``l`` periods has the same impact counts is the period; ``m`` counts the
*front* impacts (``front_impact_start``: ``x_r`` rises through
``g1 cos(gamma)``, the inner mass hits the front constraint ``k1``, towards
the head) and ``n`` the *rear* ones (``rear_impact_start``, spring ``k2``) in
``l`` periods.  No such ``l`` up to half the window: ``irregular``.
"""
from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..model.params import CapsuleParams, Fold, ParameterError

__all__ = ['BagAnalysisError', 'Recording', 'PeriodClass', 'Excitation', 'Summary',
           'STATE_TOPIC', 'COIL_TOPIC', 'IMPACTS_TOPIC', 'PARAM_EVENTS_TOPIC',
           'first_touch', 'fold_crossings', 'excitation_from_edges', 'poincare_section',
           'period_class', 'impacts_per_period', 'analyze_series', 'load_recording',
           'params_from_events', 'format_summary', 'flatten_message']

STATE_TOPIC = '/capsule/state'
COIL_TOPIC = '/coil/force'
IMPACTS_TOPIC = '/capsule/impacts'
PARAM_EVENTS_TOPIC = '/parameter_events'
SIMULATOR_NODE = 'capsule_simulator'
FRONT_IMPACT = 'front_impact_start'
FORCE_CHANGE = 'force_change'
REAR_IMPACT = 'rear_impact_start'
#: quantities of capsule/state the analysis needs
REQUIRED_STATE = ('x_c', 'x_m', 'x_r', 'v_r', 'F_x')


class BagAnalysisError(ValueError):
    """The recording cannot be analysed (missing topics or quantities)."""


# ------------------------------------------------------------------ pure functions
def first_touch(t: np.ndarray, F_x: np.ndarray) -> float | None:
    """Time of the first sample with a contact force (``F_x != 0``), None if never."""
    idx = np.flatnonzero(np.asarray(F_x) != 0.0)
    return float(np.asarray(t)[idx[0]]) if idx.size else None


def fold_crossings(t: np.ndarray, x_c: np.ndarray, L: float, R: float,
                   folds: Sequence[Fold]) -> list[float | None]:
    """Per fold, the first time the tail is past it: ``x_c - L - R > x_b + w`` (None if never)."""
    t = np.asarray(t, dtype=float)
    tail = np.asarray(x_c, dtype=float) - L - R
    out: list[float | None] = []
    for fold in folds:
        idx = np.flatnonzero(tail > fold.x_b + fold.w)
        out.append(float(t[idx[0]]) if idx.size else None)
    return out


@dataclass
class Excitation:
    """The square wave as seen in ``coil/force`` (last regime of constant period)."""

    period: float | None           #: T [s] (None: fewer than two rising edges)
    amplitude: float               #: P_d [N] of the last regime
    duty_cycle: float | None       #: D of the last regime
    rising: np.ndarray             #: period starts of the last regime [s]
    all_rising: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def frequency(self) -> float | None:
        return None if not self.period else 1.0 / self.period


def excitation_from_edges(t: np.ndarray, force: np.ndarray, rtol: float = 1e-6) -> Excitation:
    """Period, amplitude and duty cycle from ``(stamp, F_e from then on)`` messages.

    Repeated values ("hold" messages) are ignored; a rising edge is a change to a
    larger value from 0 or less.  The last regime is the run of rising edges at the
    end whose spacing equals the last spacing within ``rtol`` (relative) + 1 us.
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(force, dtype=float)
    order = np.argsort(t, kind='stable')
    t, f = t[order], f[order]
    if t.size == 0:
        return Excitation(None, 0.0, None, np.empty(0))
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = f[1:] != f[:-1]
    t, f = t[keep], f[keep]
    prev = np.concatenate(([0.0], f[:-1]))
    rise = (f > prev) & (prev <= 0.0)
    rise_idx = np.flatnonzero(rise)
    rising = t[rise_idx]
    if rising.size < 2:
        amp = float(f[rise_idx[-1]]) if rising.size else float(np.max(f, initial=0.0))
        return Excitation(None, amp, None, rising, rising)
    gaps = np.diff(rising)
    last = gaps[-1]
    tol = rtol * last + 1e-6
    start = rising.size - 2
    while start > 0 and abs(gaps[start - 1] - last) <= tol:
        start -= 1
    regime = rising[start:]
    period = float(np.mean(np.diff(regime)))
    amp = float(f[rise_idx[-1]])
    # duty: first fall after each rising edge of the regime
    duties = []
    for k, i in enumerate(rise_idx[start:]):
        if i + 1 < t.size and f[i + 1] < f[i]:
            duties.append((t[i + 1] - t[i]) / period)
    duty = float(np.median(duties)) if duties else None
    return Excitation(period, amp, duty, regime, rising)


def poincare_section(t: np.ndarray, x_r: np.ndarray, v_r: np.ndarray,
                     at: np.ndarray) -> np.ndarray:
    """``(x_r, v_r)`` at the instants ``at`` (linear interpolation), shape ``(len(at), 2)``.

    Instants outside the time series are dropped.
    """
    t = np.asarray(t, dtype=float)
    at = np.asarray(at, dtype=float)
    if t.size == 0:
        return np.empty((0, 2))
    at = at[(at >= t[0]) & (at <= t[-1])]
    return np.column_stack([np.interp(at, t, x_r), np.interp(at, t, v_r)])


def section_at(t: np.ndarray, x_r: np.ndarray, v_r: np.ndarray, starts: np.ndarray,
               edge_states: np.ndarray | None = None, tol: float = 1e-6
               ) -> tuple[np.ndarray, str]:
    """Poincare section at ``starts`` and how it was obtained.

    ``'events'``: every start has a simulator ``force_change`` event (exact state) within
    ``tol`` s; ``'samples'``: every start is a sample instant (within 1 ns); else
    ``'interpolated'`` (linear between the samples around each start).
    """
    starts = np.asarray(starts, dtype=float)
    if edge_states is not None and len(edge_states) and starts.size:
        ev = np.asarray(edge_states, dtype=float)
        order = np.argsort(ev[:, 0], kind='stable')
        ev = ev[order]
        idx = np.clip(np.searchsorted(ev[:, 0], starts), 1, len(ev) - 1) if len(ev) > 1 else \
            np.zeros(starts.size, dtype=int)
        best = idx.copy()
        if len(ev) > 1:
            left = idx - 1
            best = np.where(np.abs(ev[left, 0] - starts) <= np.abs(ev[idx, 0] - starts), left, idx)
        if np.all(np.abs(ev[best, 0] - starts) <= tol):
            return ev[best, 1:3].copy(), 'events'
    t = np.asarray(t, dtype=float)
    section = poincare_section(t, x_r, v_r, starts)
    if t.size:
        j = np.clip(np.searchsorted(t, starts), 0, t.size - 1)
        jl = np.clip(j - 1, 0, t.size - 1)
        gap = np.minimum(np.abs(t[j] - starts), np.abs(t[jl] - starts))
        if np.all(gap <= 1e-9):
            return section, 'samples'
    return section, 'interpolated'


def _grid_repeat(period: float, dt: float, limit: int = 1000) -> int | None:
    """Smallest q with q T a multiple of the sample period dt (None if none up to limit)."""
    if not dt > 0:
        return None
    for q in range(1, limit + 1):
        r = q * period / dt
        if abs(r - round(r)) < 1e-6 * max(1.0, r):
            return q
    return None


def impacts_per_period(starts: np.ndarray, event_times: np.ndarray) -> np.ndarray:
    """Number of events in each period ``[starts[i], starts[i+1])``."""
    starts = np.asarray(starts, dtype=float)
    ev = np.sort(np.asarray(event_times, dtype=float))
    if starts.size < 2:
        return np.zeros(0, dtype=int)
    pos = np.searchsorted(ev, starts, side='left')
    return np.diff(pos).astype(int)


@dataclass(frozen=True)
class PeriodClass:
    """``P-l-m-n`` (or irregular) of the steady state."""

    l: int | None      # noqa: E741 - the paper's name
    m: int | None
    n: int | None
    periods: int       #: periods examined
    mismatch: float    #: worst normalized distance between points l periods apart

    @property
    def periodic(self) -> bool:
        return self.l is not None

    @property
    def label(self) -> str:
        return f'P-{self.l}-{self.m}-{self.n}' if self.periodic else 'irregular'

    @property
    def paper_label(self) -> str:
        """Front and rear counts swapped (``P-1-0-2`` -> ``P-1-2-0``, see classify.py)."""
        return f'P-{self.l}-{self.n}-{self.m}' if self.periodic else 'irregular'

    def __str__(self) -> str:
        return self.label


def period_class(section: np.ndarray, front: np.ndarray, rear: np.ndarray,
                 scale: tuple[float, float], rtol: float = 1e-3,
                 max_period: int | None = None) -> PeriodClass:
    """Classify the steady state from its Poincare section and impact counts.

    ``section``: ``(K+1, 2)`` points at consecutive period starts; ``front``/``rear``:
    ``(K,)`` impact counts of the K periods between them; ``scale``: ranges of
    ``x_r`` and ``v_r`` over the window (the tolerance is relative to at least these).  The classification is
    :func:`capsule_ros.analysis.classify.classify` (Sec. 3.3 analyses) when that
    module is there, else the same rule here: the smallest ``l <= K//2`` whose
    points repeat after ``l`` periods within ``rtol`` and whose counts repeat too.
    """
    pts = np.asarray(section, dtype=float)
    front = np.asarray(front, dtype=int)
    rear = np.asarray(rear, dtype=int)
    K = front.size
    if pts.shape[0] != K + 1 or rear.size != K:
        raise ValueError(f'section has {pts.shape[0]} points for {K} periods (need K + 1)')
    sx = scale[0] if scale[0] > 0 else 1.0
    sv = scale[1] if scale[1] > 0 else 1.0
    norm = pts / np.array([sx, sv])
    top = K // 2 if max_period is None else min(K // 2, max_period)
    try:
        from .classify import classify
    except ImportError:  # pragma: no cover - the Sec. 3.3 module is missing
        classify = None
    if classify is not None and top >= 1:
        mc = classify(pts, front, rear, max_period=top, rtol=rtol, floor=(sx, sv))
        if mc.period is None:
            d = min(float(np.max(np.abs(norm[l:] - norm[:-l]))) for l in range(1, top + 1))
            return PeriodClass(None, None, None, K, d)
        l = mc.period  # noqa: E741
        d = float(np.max(np.abs(norm[l:] - norm[:-l])))
        return PeriodClass(l, mc.front, mc.rear, K, d)
    best = math.inf
    for l in range(1, top + 1):  # noqa: E741
        d = float(np.max(np.abs(norm[l:] - norm[:-l])))
        best = min(best, d)
        if d > rtol:
            continue
        if np.array_equal(front[l:], front[:-l]) and np.array_equal(rear[l:], rear[:-l]):
            return PeriodClass(l, int(front[-l:].sum()), int(rear[-l:].sum()), K, d)
    return PeriodClass(None, None, None, K, best if math.isfinite(best) else float('nan'))


@dataclass
class Summary:
    """What :func:`analyze_series` found (SI units, simulation time)."""

    t0: float
    t1: float
    x0: float
    x1: float
    samples: int
    first_touch: float | None
    folds: list[Fold]
    crossings: list[float | None]
    excitation: Excitation | None
    steady_starts: np.ndarray
    section: np.ndarray
    period: PeriodClass | None
    front_per_period: float | None
    rear_per_period: float | None
    impacts_recorded: bool
    notes: list[str] = field(default_factory=list)
    #: how the section was taken: 'events' (exact), 'samples' (exact), 'interpolated', ''
    section_method: str = ''

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    @property
    def distance(self) -> float:
        return self.x1 - self.x0

    @property
    def mean_speed(self) -> float | None:
        return self.distance / self.duration if self.duration > 0 else None


def analyze_series(t: np.ndarray, state: Mapping[str, np.ndarray], *, L: float, R: float,
                   folds: Sequence[Fold], coil_t: np.ndarray | None = None,
                   coil_f: np.ndarray | None = None,
                   impacts: Mapping[str, np.ndarray] | None = None,
                   steady_periods: int = 20, rtol: float = 1e-3,
                   edge_states: np.ndarray | None = None) -> Summary:
    """Summary of one run from arrays: ``state`` maps quantity names to arrays over ``t``.

    ``coil_t``/``coil_f``: ``coil/force`` stamps and values (None: take the edges of
    ``state['F_e']`` if present).  ``impacts``: event name -> times (None: not recorded).
    """
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        raise BagAnalysisError('no capsule/state samples')
    missing = [k for k in REQUIRED_STATE if k not in state]
    if missing:
        raise BagAnalysisError(f'capsule/state lacks {", ".join(missing)}')
    x_c = np.asarray(state['x_c'], dtype=float)
    notes: list[str] = []
    exc = None
    if coil_t is not None and len(coil_t):
        exc = excitation_from_edges(coil_t, coil_f)
    elif 'F_e' in state:
        exc = excitation_from_edges(t, state['F_e'])
        notes.append('excitation period taken from F_e of capsule/state (no coil/force messages)')
    else:
        notes.append('no coil/force messages and no F_e: excitation period unknown')
    starts = np.empty(0)
    section = np.empty((0, 2))
    how = ''
    pclass = None
    front_pp = rear_pp = None
    if exc is not None and exc.period:
        inside = exc.rising[(exc.rising >= t[0]) & (exc.rising <= t[-1])]
        starts = inside[-(steady_periods + 1):]
        if starts.size >= 3:
            x_r = np.asarray(state['x_r'], dtype=float)
            v_r = np.asarray(state['v_r'], dtype=float)
            section, how = section_at(t, x_r, v_r, starts, edge_states)
            if how == 'interpolated':
                q = _grid_repeat(exc.period, float(np.median(np.diff(t))))
                notes.append('the period starts fall between capsule/state samples (T is not a '
                             'multiple of the publish period) and the recording has no '
                             'force_change events: the Poincare section is interpolated, so a '
                             'motion may be reported with a multiple of its period'
                             + (f' (the sampling repeats every {q} periods)' if q else '')
                             + '; record with publish_rate a multiple of the frequency')
            win = (t >= starts[0]) & (t <= starts[-1])
            scale = (float(np.ptp(x_r[win])), float(np.ptp(v_r[win])))
            if impacts is not None:
                front = impacts_per_period(starts, impacts.get(FRONT_IMPACT, np.empty(0)))
                rear = impacts_per_period(starts, impacts.get(REAR_IMPACT, np.empty(0)))
                pclass = period_class(section, front, rear, scale, rtol)
                front_pp = float(front.mean())
                rear_pp = float(rear.mean())
            else:
                notes.append('capsule/impacts not recorded: no impact counts, no P-l-m-n')
            if starts.size - 1 < steady_periods:
                notes.append(f'only {starts.size - 1} complete excitation periods in the recording '
                             f'(steady state wants {steady_periods})')
        else:
            notes.append(f'only {max(starts.size - 1, 0)} complete excitation periods: '
                         'no steady-state analysis')
    elif exc is not None:
        notes.append('fewer than two rising edges of the excitation: period unknown')
    return Summary(
        t0=float(t[0]), t1=float(t[-1]), x0=float(x_c[0]), x1=float(x_c[-1]), samples=int(t.size),
        first_touch=first_touch(t, state['F_x']), folds=list(folds),
        crossings=fold_crossings(t, x_c, L, R, folds), excitation=exc, steady_starts=starts,
        section=section, period=pclass, front_per_period=front_pp, rear_per_period=rear_pp,
        impacts_recorded=impacts is not None, notes=notes, section_method=how)


# ------------------------------------------------------------------ reading a recording
def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


_PV_FIELD = {1: 'bool_value', 2: 'integer_value', 3: 'double_value', 4: 'string_value',
             5: 'byte_array_value', 6: 'bool_array_value', 7: 'integer_array_value',
             8: 'double_array_value', 9: 'string_array_value'}


def _param_value(value: Any) -> Any:
    name = _PV_FIELD.get(int(value.type))
    if name is None:
        return None
    v = getattr(value, name)
    return list(v) if name.endswith('array_value') else v


def params_from_events(events: Iterable[Any], node: str = SIMULATOR_NODE) -> dict[str, Any]:
    """Flat parameters of ``node`` from rcl_interfaces/ParameterEvent messages (last value wins)."""
    flat: dict[str, Any] = {}
    for ev in events:
        name = str(ev.node).rstrip('/')
        if name.rsplit('/', 1)[-1] != node:
            continue
        for p in list(ev.new_parameters) + list(ev.changed_parameters):
            v = _param_value(p.value)
            if v is not None:
                flat[p.name] = v
        for p in ev.deleted_parameters:
            flat.pop(p.name, None)
    return flat


@dataclass
class Recording:
    """The topics of one MCAP file the analysis uses, as arrays (sim time in s)."""

    path: Path
    t: np.ndarray
    state: dict[str, np.ndarray]
    coil_t: np.ndarray
    coil_f: np.ndarray
    impacts: dict[str, np.ndarray] | None
    sim_params: dict[str, Any]
    topics: dict[str, str]             #: topic -> type of every topic seen
    counts: dict[str, int]
    wall_duration: float               #: log time span of all messages [s]
    truncated: str | None              #: why reading stopped early (None: complete)
    messages: dict[str, list] = field(default_factory=dict)  #: (log_ns, msg) of extra topics
    paths: list[Path] = field(default_factory=list)          #: files read (split runs: several)
    #: (t, x_r, v_r) of the simulator's ``force_change`` events, when it publishes them
    edge_states: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    notes: list[str] = field(default_factory=list)


def _norm(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def load_recording(path: str | os.PathLike | Sequence[str | os.PathLike],
                   extra_topics: Iterable[str] = ()) -> Recording:
    """Read the analysis topics (and ``extra_topics``, kept as decoded messages).

    ``path``: one file, or the files of one split run in order (``run_0.mcap``,
    ``run_1.mcap`` ...).  Raises :class:`capsule_ros.bag.NotMcapError` (not MCAP,
    empty) or :class:`BagAnalysisError` (no ``capsule/state`` or it lacks
    quantities).  A truncated file is read as far as it goes (``truncated`` says
    where it stopped).  When the simulator was reset (its stamps go back), only
    the run after the last reset is kept (``notes`` says so).
    """
    from ..bag.reader import TruncatedBagWarning, read_messages, summary

    paths = [Path(path)] if isinstance(path, (str, os.PathLike)) else [Path(x) for x in path]
    if not paths:
        raise FileNotFoundError('no recording given')
    for p in paths:
        if not p.exists():
            raise FileNotFoundError(f'{p} does not exist')
    extra = {_norm(x) for x in extra_topics}
    st_t: list[int] = []
    st_log: list[int] = []
    rows: list[Sequence[float]] = []
    names: tuple[str, ...] | None = None
    coil: list[tuple[int, int, float]] = []          # (log, stamp, F_e)
    impacts: list[tuple[int, str, float]] = []       # (log, name, t)
    edges: list[tuple[int, float, float, float]] = []  # force_change events: (log, t, x_r, v_r)
    events: list[Any] = []
    extras: dict[str, list] = {x: [] for x in extra}
    topics: dict[str, str] = {}
    counts: dict[str, int] = {}
    log_lo = log_hi = None
    truncated = []
    renamed = False
    wanted = [STATE_TOPIC, COIL_TOPIC, IMPACTS_TOPIC, PARAM_EVENTS_TOPIC, *extra]
    for p in paths:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            info = summary(p)   # cheap next to decoding: types, counts, times of every topic
        for name, ts in info.topics.items():
            topics.setdefault(name, ts.type)
            if ts.message_count:
                counts[name] = counts.get(name, 0) + ts.message_count
        if info.start_ns is not None:
            log_lo = info.start_ns if log_lo is None else min(log_lo, info.start_ns)
            log_hi = info.end_ns if log_hi is None else max(log_hi, info.end_ns)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always')
            for topic, log_ns, msg in read_messages(p, topics=wanted):
                if topic in extras:
                    extras[topic].append((log_ns, msg))
                if isinstance(msg, (bytes, bytearray)):
                    continue
                if topic == STATE_TOPIC:
                    n = tuple(msg.name)
                    if names is None:
                        names = n
                    elif n != names:
                        renamed = True
                        continue
                    st_t.append(_stamp(msg.header))
                    st_log.append(log_ns)
                    rows.append(msg.position)
                elif topic == COIL_TOPIC:
                    coil.append((log_ns, _stamp(msg.header), float(msg.wrench.force.x)))
                elif topic == IMPACTS_TOPIC:
                    for status in msg.status:
                        vals = {kv.key: kv.value for kv in status.values}
                        try:
                            te = float(vals['t'])
                        except (KeyError, ValueError):
                            te = _stamp(msg.header) * 1e-9
                        impacts.append((log_ns, status.name, te))
                        if status.name == FORCE_CHANGE:
                            try:
                                edges.append((log_ns, te, float(vals['x_r']), float(vals['v_r'])))
                            except (KeyError, ValueError):
                                pass
                elif topic == PARAM_EVENTS_TOPIC:
                    events.append(msg)
        for w in caught:
            if issubclass(w.category, TruncatedBagWarning):
                truncated.append(str(w.message))
            elif 'cannot decode' not in str(w.message):
                warnings.warn(w.message, w.category)
    where = paths[0] if len(paths) == 1 else f'{paths[0]} (+{len(paths) - 1} split files)'
    if names is None:
        seen = ', '.join(sorted(counts)) or 'none'
        raise BagAnalysisError(f'{where}: no {STATE_TOPIC} messages (sensor_msgs/JointState of '
                               f'capsule_simulator) to analyse; topics with messages: {seen}')
    missing = [k for k in REQUIRED_STATE if k not in names]
    if missing:
        raise BagAnalysisError(f'{where}: {STATE_TOPIC} lacks the quantities '
                               f'{", ".join(missing)} (it names {", ".join(names)})')
    width = len(names)
    keep = [i for i, r in enumerate(rows) if len(r) == width]
    t = np.asarray([st_t[i] for i in keep], dtype=np.int64)
    logs = np.asarray([st_log[i] for i in keep], dtype=np.int64)
    arr = np.array([rows[i] for i in keep], dtype=float).reshape(-1, width)
    notes = []
    back = np.flatnonzero(np.diff(t) < 0) + 1 if t.size > 1 else np.empty(0, dtype=int)
    since_log = None
    if back.size:
        r = int(back[-1])
        since_log = int(logs[r - 1])
        notes.append(f'the simulation time went back {back.size} time(s) (reset); analysed the '
                     f'run after the last one ({t.size - r} of {t.size} samples)')
        t, arr = t[r:], arr[r:]
    order = np.argsort(t, kind='stable')
    t, arr = t[order], arr[order]
    coil_kept = [c for c in coil if since_log is None or c[0] > since_log]
    imp: dict[str, list[float]] = {}
    for log_ns, name, te in impacts:
        if since_log is None or log_ns > since_log:
            imp.setdefault(name, []).append(te)
    edge_states = np.array([e[1:] for e in edges if since_log is None or e[0] > since_log],
                           dtype=float).reshape(-1, 3)
    rec = Recording(
        path=paths[0], t=t * 1e-9, edge_states=edge_states, state={n: arr[:, i] for i, n in enumerate(names)},
        coil_t=np.asarray([c[1] for c in coil_kept], dtype=np.int64) * 1e-9,
        coil_f=np.asarray([c[2] for c in coil_kept], dtype=float),
        impacts={k: np.asarray(v) for k, v in imp.items()} if IMPACTS_TOPIC in topics else None,
        sim_params=params_from_events(events), topics=topics, counts=counts,
        wall_duration=((log_hi - log_lo) * 1e-9) if log_lo is not None else 0.0,
        truncated='; '.join(truncated) or None, messages=extras, paths=paths, notes=notes)
    if renamed:
        warnings.warn(f'{where}: {STATE_TOPIC} changed its list of names; later messages ignored')
    return rec


def params_for(rec: Recording, config: str | os.PathLike | None) -> tuple[CapsuleParams, str]:
    """Capsule parameters of the run: the simulator's (recorded) or the parameters file's."""
    from ..config import load_capsule_params

    flat = rec.sim_params
    if flat and all(k in flat for k in ('folds.position', 'folds.height', 'folds.half_width')):
        try:
            return CapsuleParams.from_flat(flat), f'the recording ({PARAM_EVENTS_TOPIC})'
        except ParameterError as exc:
            warnings.warn(f'recorded simulator parameters unusable ({exc}); using the file')
    params = load_capsule_params(config, {})
    return params, f'{config or "config/default.yaml"}'


# ------------------------------------------------------------------ CSV flattening
def flatten_message(msg: Any, prefix: str = '', out: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{dotted.field: value}`` of a decoded message.

    Nested messages become dotted names, sequences ``field[i]``; a message with a
    ``name`` string list (JointState) names the elements of its same-length
    sequences by those names (``position.x_c``).
    """
    if out is None:
        out = {}
    slots = getattr(type(msg), '__slots__', None)
    if slots is None:
        out[prefix or 'value'] = msg
        return out
    labels = None
    names = getattr(msg, 'name', None) if 'name' in slots else None
    if isinstance(names, (list, tuple)) and all(isinstance(n, str) for n in names):
        labels = list(names)
    for slot in slots:
        value = getattr(msg, slot)
        key = f'{prefix}.{slot}' if prefix else slot
        if isinstance(value, (list, tuple)) or hasattr(value, 'tobytes'):
            seq = list(value)
            if slot == 'name' and labels is not None:
                out[key] = ';'.join(seq)
                continue
            use = labels if labels is not None and len(labels) == len(seq) else None
            for i, item in enumerate(seq):
                sub = f'{key}.{use[i]}' if use else f'{key}[{i}]'
                if getattr(type(item), '__slots__', None) is not None:
                    flatten_message(item, sub, out)
                else:
                    out[sub] = item
        elif isinstance(value, (bytes, bytearray)):
            out[key] = value.hex()
        elif getattr(type(value), '__slots__', None) is not None:
            flatten_message(value, key, out)
        else:
            out[key] = value
    return out


def write_topic_csv(path: str | os.PathLike, messages: Sequence[tuple[int, Any]]) -> tuple[Path, int]:
    """CSV of ``(log_ns, msg)`` pairs: ``log_time_ns`` then the flattened fields."""
    import csv

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flat = [flatten_message(m) if not isinstance(m, (bytes, bytearray)) else {'raw_cdr': m.hex()}
            for _, m in messages]
    columns: dict[str, None] = {}
    for row in flat:
        for k in row:
            columns.setdefault(k, None)
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['log_time_ns', *columns])
        for (log_ns, _), row in zip(messages, flat):
            w.writerow([log_ns, *(_cell(row.get(k, '')) for k in columns)])
    return path, len(flat)


def _cell(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bool):
        return int(v)
    return v


# ------------------------------------------------------------------ text
def _ms(v: float | None) -> str:
    return 'never' if v is None else f'{v:.4f} s'


def format_summary(s: Summary, rec: Recording | None = None, params_source: str = '') -> str:
    """Human-readable summary (what ``capsule-ros analyze`` prints)."""
    lines = []
    if rec is not None:
        files = '' if len(rec.paths) <= 1 else f' and {len(rec.paths) - 1} more split file(s)'
        lines.append(f'recording: {rec.path}{files} ({sum(rec.counts.values())} messages on '
                     f'{len(rec.counts)} topics, {rec.wall_duration:.3f} s wall time)')
        if rec.truncated:
            lines.append(f'WARNING: file truncated (not closed properly); analysed what was '
                         f'readable: {rec.truncated}')
    lines.append(f'simulated time: {s.t0:.4f} .. {s.t1:.4f} s (duration {s.duration:.4f} s, '
                 f'{s.samples} capsule/state samples)')
    speed = s.mean_speed
    lines.append(f'distance: x_c {s.x0 * 1e3:.4f} -> {s.x1 * 1e3:.4f} mm = {s.distance * 1e3:.4f} mm; '
                 f'mean progression speed {"n/a" if speed is None else f"{speed * 1e3:.4f} mm/s"}')
    lines.append(f'first contact with a fold (F_x != 0): {_ms(s.first_touch)}')
    if params_source:
        lines.append(f'folds (from {params_source}): {len(s.folds)}')
    for i, (fold, tc) in enumerate(zip(s.folds, s.crossings)):
        lines.append(f'  fold {i}: x_b = {fold.x_b * 1e3:.3f} mm, h = {fold.h * 1e3:.3f} mm, '
                     f'w = {fold.w * 1e3:.3f} mm: ' +
                     ('not crossed' if tc is None else f'crossed (tail past x_b + w) at {tc:.4f} s'))
    exc = s.excitation
    if exc is not None and exc.period:
        duty = 'n/a' if exc.duty_cycle is None else f'{exc.duty_cycle:.4f}'
        lines.append(f'excitation (coil/force, last regime): T = {exc.period * 1e3:.4f} ms '
                     f'({1 / exc.period:.4f} Hz), P_d = {exc.amplitude * 1e3:.4f} mN, D = {duty}')
    else:
        lines.append('excitation: period unknown')
    if s.steady_starts.size >= 2:
        k = s.steady_starts.size - 1
        lines.append(f'steady state: last {k} periods from t = {s.steady_starts[0]:.4f} s')
    if s.period is not None:
        paper = (f'; {s.period.paper_label} with front and rear swapped as the paper reads them'
                 if s.period.periodic and s.period.m != s.period.n else '')
        doubt = (' UNRELIABLE (interpolated Poincare section, see the note)'
                 if s.section_method == 'interpolated' else '')
        lines.append(f'period class: {s.period.label}{doubt} (P-l-m-n: m front impacts on the k1 '
                     f'constraint, towards the head, n rear impacts on k2, in l periods{paper}; '
                     f'max normalized mismatch {s.period.mismatch:.2e})')
    if s.front_per_period is not None:
        lines.append(f'impacts per period: front {s.front_per_period:.3f}, '
                     f'rear {s.rear_per_period:.3f}')
    for note in (rec.notes if rec is not None else []) + s.notes:
        lines.append(f'note: {note}')
    return '\n'.join(lines)
