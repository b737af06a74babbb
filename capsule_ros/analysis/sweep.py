"""Forward continuation in ``P_d`` and critical-force sweeps (Sec. 3.3, Figs. 8-13).

The paper's method: for each value of the driven force ``P_d`` integrate 300
excitation periods, drop the first 280 as transient, record the steady motion
of the last 20, then raise ``P_d`` by one step and start from the final state
(forward continuation), until the capsule crosses the fold.

*Crossed* (:func:`crossed_position`): the tail tip has passed the far edge of the
studied fold, ``x_c - L - R > x_b + w`` (``x_c`` is the head-sphere centre, the
paper's capsule position).  It is tested at every period start; once it holds
the run of that ``P_d`` stops and so does the continuation.  The *critical
force* is the first ``P_d`` that crosses; the colour of the boundary (Figs. 8a,
11a-13a) is the class of the last steady motion before it (the highest ``P_d``
that did not cross), as in the paper's "P-1-2-0 ... before the fold crossing".

Only the Poincare samples (the period starts) and the impact events are asked
of the integrator.  The *studied fold* is the first fold whose far edge lies
ahead of the tail at the start.

Sweeps go through any :class:`concurrent.futures.Executor`: one task is a pure
top-level function of picklable arguments (parameters as a flat dict), so
``run_sweep(tasks, executor)`` works the same with a ``ProcessPoolExecutor`` or
a cluster's executor (e.g. ``dask.distributed.Client().get_executor()``).
"""
from __future__ import annotations

import math
import time
from concurrent.futures import Executor, as_completed
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from ..model.params import CapsuleParams, Fold, ParameterError
from .classify import MotionClass, classify, impacts_per_period

__all__ = ['ContinuationSettings', 'StepResult', 'Continuation', 'steady_series', 'crossing_series', 'crossed_position',
           'studied_fold', 'pd_grid', 'continuation', 'critical_force', 'critical_force_task',
           'run_sweep', 'vary_params', 'CALIBRATED_FREQUENCY', 'CALIBRATED_DUTY']

#: defaults chosen by the calibration sweep of docs/sec33.md (scripts/calibrate_sec33.py)
CALIBRATED_FREQUENCY = 25.0
CALIBRATED_DUTY = 0.4


@dataclass(frozen=True)
class ContinuationSettings:
    """Excitation shape and run lengths of the continuation (SI)."""

    frequency: float = CALIBRATED_FREQUENCY   #: 1/T [Hz]
    duty: float = CALIBRATED_DUTY             #: D of eq. (28)
    n_periods: int = 300                      #: periods per value of P_d
    n_record: int = 20                        #: last periods recorded (300 - 280)
    chunk: int = 50                           #: periods per integrator call (crossing checks)
    x0: float = 0.0                           #: initial head-centre position x_c [m]
    rtol: float = 1e-6                        #: integrator tolerances
    atol: float = 1e-9
    max_period: int = 10                      #: classifier: longest period looked for
    class_rtol: float = 1e-3                  #: classifier: repeat tolerance (relative)

    def __post_init__(self) -> None:
        if not (self.frequency > 0 and math.isfinite(self.frequency)):
            raise ParameterError(f'frequency must be > 0, got {self.frequency!r}')
        if not (0.0 < self.duty < 1.0):
            raise ParameterError(f'duty must be in (0, 1), got {self.duty!r}')
        if not (1 <= self.n_record <= self.n_periods):
            raise ParameterError(f'need 1 <= n_record ({self.n_record}) <= n_periods ({self.n_periods})')
        if self.chunk < 1:
            raise ParameterError(f'chunk must be >= 1, got {self.chunk}')

    @property
    def period(self) -> float:
        return 1.0 / self.frequency


@dataclass
class StepResult:
    """The steady motion at one value of ``P_d``."""

    P_d: float
    label: str            #: 'P-l-m-n', 'irregular', or 'crossed'
    period: int | None
    front: int
    rear: int
    crossed: bool
    x_c: float            #: head-centre position at the end of the run [m]
    section: np.ndarray   #: (n_record + 1, 5): t, x_r, v_r, x_c, v_c at the period starts
    wall: float = 0.0     #: seconds spent
    end_state: Any = None  #: dynamics State at the end of the run (t = n T)


@dataclass
class Continuation:
    """A forward continuation: its steps in order; ``critical`` = first crossing P_d."""

    steps: list[StepResult] = field(default_factory=list)
    critical: float | None = None

    @property
    def before_crossing(self) -> StepResult | None:
        """The last step that did not cross (its class colours the boundary)."""
        for s in reversed(self.steps):
            if not s.crossed:
                return s
        return None


def studied_fold(params: CapsuleParams, x0: float) -> Fold:
    """First fold whose far edge is ahead of the tail tip at ``x_c = x0``."""
    tail = x0 - params.L - params.R
    for f in params.folds:
        if f.x_b + f.w >= tail:
            return f
    raise ParameterError(f'no fold ahead of the capsule at x_c = {x0!r} m')


def crossed_position(params: CapsuleParams, fold: Fold) -> float:
    """``x_c`` beyond which the fold counts as crossed: tail tip past ``x_b + w``."""
    return fold.x_b + fold.w + params.L + params.R


def pd_grid(start: float, stop: float, step: float) -> np.ndarray:
    """``start, start + step, ...`` up to ``stop`` inclusive (computed from the index and
    rounded to 12 significant digits, so 0.2 mN steps give 0.0214, not 0.021400000000000002)."""
    if not step > 0:
        raise ParameterError(f'step must be > 0, got {step!r}')
    if stop < start:
        raise ParameterError(f'end {stop!r} is below the start {start!r}')
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return np.array([float(f'{v:.12g}') for v in start + step * np.arange(n)])


class _Runner:
    """One parameter set: the integrator, the studied fold, the running state."""

    def __init__(self, params: CapsuleParams, settings: ContinuationSettings, rmap=None) -> None:
        from ..mapcache import load_or_build
        from ..model.dynamics import Dynamics, EventKind

        self.params = params
        self.settings = settings
        self.rmap = rmap if rmap is not None else load_or_build(params, model='G')
        self.dyn = Dynamics(params, self.rmap, rtol=settings.rtol, atol=settings.atol)
        self.front_kind = int(EventKind.FRONT_IMPACT_START)
        self.rear_kind = int(EventKind.REAR_IMPACT_START)
        self.fold = studied_fold(params, settings.x0)
        self.x_cross = crossed_position(params, self.fold)
        self.state = self.dyn.initial_state(settings.x0)
        self.n = 0   # period index of self.state.t (t = n T)
        T = settings.period
        # classifier scales: lengths (x_r, x_c drifting) at least the front gap
        # g1, velocities (v_r, v_c) at least 1 cm/s -- so the tolerance sits above the
        # integrator's noise (~1e-8 m, ~1e-6 m/s at rtol 1e-6) and below what a plot resolves
        self.groups = (0, 1, 1, 0)
        self.floor = (max(params.g1, 1e-4), 1e-2)
        self._T = T

    def _forcing(self, P_d: float, n0: int, n1: int) -> np.ndarray:
        """eq. (28) edges of periods n0 .. n1-1 (on at nT, off at (n + D)T), from the index."""
        T, D = self._T, self.settings.duty
        k = np.arange(n0, n1, dtype=np.float64)
        f = np.empty((2 * k.size, 2))
        f[0::2, 0], f[0::2, 1] = k * T, P_d
        f[1::2, 0], f[1::2, 1] = (k + D) * T, 0.0
        return f

    def run(self, P_d: float) -> StepResult:
        """300 periods at ``P_d`` from the current state; classify the last 20."""
        t0 = time.perf_counter()
        st = self.settings
        T = self._T
        n_start = self.n
        n_rec0 = n_start + st.n_periods - st.n_record
        rows: list[np.ndarray] = []
        events: list[np.ndarray] = []
        crossed = False
        done = 0
        while done < st.n_periods:
            m = min(st.chunk, st.n_periods - done)
            a, b = n_start + done, n_start + done + m
            times = np.arange(a if done == 0 else a + 1, b + 1, dtype=np.float64) * T
            res = self.dyn.advance(self.state, b * T, self._forcing(P_d, a, b + 1), times)
            self.state = res.state
            self.state.t = b * T   # exactly the index time (no drift)
            self.n = b
            done += m
            rows.append(res.samples)
            if len(res.events):
                ev = res.events[res.events['t'] >= n_rec0 * T]
                if len(ev):
                    events.append(np.array(ev))
            if np.any(res.samples[:, 3] > self.x_cross) or self.state.x_c > self.x_cross:
                crossed = True
                break
        if crossed:
            sec = np.empty((0, 5))
            return StepResult(P_d, 'crossed', None, 0, 0, True, self.state.x_c,
                              sec, time.perf_counter() - t0, self.state.copy())
        samples = np.concatenate(rows)[-(st.n_record + 1):]
        cls = self._classify(samples, events)
        sec = np.column_stack([samples[:, 0], samples[:, 1] - samples[:, 3],
                               samples[:, 2] - samples[:, 4], samples[:, 3], samples[:, 4]])
        return StepResult(P_d, cls.label, cls.period, cls.front, cls.rear, False,
                          self.state.x_c, sec, time.perf_counter() - t0, self.state.copy())

    def _classify(self, samples: np.ndarray, events: list[np.ndarray]) -> MotionClass:
        t = samples[:, 0]
        x_r = samples[:, 1] - samples[:, 3]
        v_r = samples[:, 2] - samples[:, 4]
        v_c = samples[:, 4]
        section = np.column_stack([x_r, v_r, v_c, samples[:, 3]])
        if events:
            ev = np.concatenate(events)
            fc, rc = impacts_per_period(ev['t'], ev['kind'], t, self.front_kind, self.rear_kind)
        else:
            fc = rc = np.zeros(t.size - 1, dtype=np.int64)
        return classify(section, fc, rc, max_period=self.settings.max_period,
                        rtol=self.settings.class_rtol, groups=self.groups,
                        floor=self.floor, drift=(3,))


def steady_series(params: CapsuleParams, step: StepResult, settings: ContinuationSettings,
                  n_periods: int = 5, samples_per_period: int = 400, rmap=None
                  ) -> dict[str, np.ndarray]:
    """Dense time series of ``n_periods`` more periods from the end of ``step`` (same P_d).

    The motion is steady there, so these periods show the recorded motion (Figs. 9b-e);
    the continuation itself is not touched.  Keys: t, x_m, v_m, x_c, v_c, x_r, v_r.
    """
    from ..mapcache import load_or_build
    from ..model.dynamics import Dynamics
    if step.end_state is None:
        raise ValueError('the step has no end state')
    rmap = rmap if rmap is not None else load_or_build(params, model='G')
    dyn = Dynamics(params, rmap, rtol=settings.rtol, atol=settings.atol)
    T, D = settings.period, settings.duty
    n0 = int(round(step.end_state.t / T))
    k = np.arange(n0, n0 + n_periods + 1, dtype=np.float64)
    forcing = np.empty((2 * k.size, 2))
    forcing[0::2, 0], forcing[0::2, 1] = k * T, step.P_d
    forcing[1::2, 0], forcing[1::2, 1] = (k + D) * T, 0.0
    t = (n0 + np.arange(n_periods * samples_per_period + 1) / samples_per_period) * T
    t[0], t[-1] = step.end_state.t, (n0 + n_periods) * T
    res = dyn.advance(step.end_state, t[-1], forcing, t)
    s = res.samples
    return {'t': s[:, 0], 'x_m': s[:, 1], 'v_m': s[:, 2], 'x_c': s[:, 3], 'v_c': s[:, 4],
            'x_r': s[:, 1] - s[:, 3], 'v_r': s[:, 2] - s[:, 4]}


def crossing_series(params: CapsuleParams, start: StepResult, P_d: float,
                    settings: ContinuationSettings, samples_per_period: int = 40,
                    after: int = 5, rmap=None) -> dict[str, np.ndarray]:
    """Dense time series of the run at ``P_d`` from the end state of ``start`` (the step
    before it in the continuation), up to ``after`` periods past the crossing or
    ``settings.n_periods`` periods (Fig. 8b/c). Keys as :func:`steady_series`, plus
    ``crossed_at`` (time of the first sample past the crossing position, or NaN)."""
    from ..mapcache import load_or_build
    from ..model.dynamics import Dynamics
    if start.end_state is None:
        raise ValueError('the step has no end state')
    rmap = rmap if rmap is not None else load_or_build(params, model='G')
    dyn = Dynamics(params, rmap, rtol=settings.rtol, atol=settings.atol)
    x_cross = crossed_position(params, studied_fold(params, settings.x0))
    T, D = settings.period, settings.duty
    n0 = int(round(start.end_state.t / T))
    state, parts, crossed_at, n = start.end_state, [], math.nan, 0
    while n < settings.n_periods:
        k = np.arange(n0 + n, n0 + n + 2, dtype=np.float64)
        forcing = np.empty((4, 2))
        forcing[0::2, 0], forcing[0::2, 1] = k * T, P_d
        forcing[1::2, 0], forcing[1::2, 1] = (k + D) * T, 0.0
        t = (n0 + n + np.arange(samples_per_period + 1) / samples_per_period) * T
        t[0] = state.t
        res = dyn.advance(state, (n0 + n + 1) * T, forcing, t)
        state = res.state
        parts.append(res.samples if not parts else res.samples[1:])
        n += 1
        if math.isnan(crossed_at):
            hit = np.nonzero(res.samples[:, 3] > x_cross)[0]
            if hit.size:
                crossed_at = float(res.samples[hit[0], 0])
        elif state.t >= crossed_at + after * T:
            break
    s = np.concatenate(parts)
    return {'t': s[:, 0], 'x_m': s[:, 1], 'v_m': s[:, 2], 'x_c': s[:, 3], 'v_c': s[:, 4],
            'x_r': s[:, 1] - s[:, 3], 'v_r': s[:, 2] - s[:, 4], 'crossed_at': crossed_at}


def continuation(params: CapsuleParams, pd_values: Iterable[float],
                 settings: ContinuationSettings = ContinuationSettings(), rmap=None,
                 on_step: Callable[[StepResult], None] | None = None,
                 stop_on_cross: bool = True) -> Continuation:
    """Forward continuation over ``pd_values`` (increasing) from rest at ``settings.x0``."""
    runner = _Runner(params, settings, rmap)
    out = Continuation()
    for pd in pd_values:
        step = runner.run(float(pd))
        out.steps.append(step)
        if on_step is not None:
            on_step(step)
        if step.crossed:
            out.critical = step.P_d
            if stop_on_cross:
                break
    return out


def critical_force(params: CapsuleParams, pd_from: float, pd_to: float, pd_step: float,
                   settings: ContinuationSettings = ContinuationSettings(),
                   coarse_step: float = 0.0, rmap=None) -> dict[str, Any]:
    """Critical driven force of one parameter set by forward continuation.

    ``coarse_step = 0``: the paper's method, every ``pd_step`` from ``pd_from``.
    ``coarse_step > 0`` (a multiple of ``pd_step``): continue in coarse steps until
    a crossing, then go back to the state of the last coarse value that did not
    cross and continue in fine steps from there (each fine value from the state of
    the previous one) up to the crossing.  The fine values below that bracket see
    a coarser history, so on multistable stretches the result can differ.
    """
    t0 = time.perf_counter()
    fine = pd_grid(pd_from, pd_to, pd_step)
    n_runs = 0
    history: list[tuple[float, str]] = []
    if coarse_step > 0:
        ratio = int(round(coarse_step / pd_step))
        if ratio < 2 or abs(ratio * pd_step - coarse_step) > 1e-9 * coarse_step:
            raise ParameterError(f'coarse step {coarse_step!r} must be a multiple >= 2 of the '
                                 f'step {pd_step!r}')
        runner = _Runner(params, settings, rmap)
        coarse_idx = list(range(0, fine.size, ratio))
        if coarse_idx[-1] != fine.size - 1:
            coarse_idx.append(fine.size - 1)
        saved = (runner.state.copy(), runner.n)
        last_ok: StepResult | None = None
        hit = None
        for i in coarse_idx:
            step = runner.run(float(fine[i]))
            n_runs += 1
            history.append((step.P_d, step.label))
            if step.crossed:
                hit = i
                break
            saved, last_ok, last_i = (runner.state.copy(), runner.n), step, i
        if hit is None:
            return _cf_result(None, last_ok, n_runs, t0, history)
        if last_ok is None:            # crossed at the first value already
            return _cf_result(float(fine[hit]), None, n_runs, t0, history)
        runner.state, runner.n = saved[0].copy(), saved[1]
        for i in range(last_i + 1, fine.size):
            step = runner.run(float(fine[i]))
            n_runs += 1
            history.append((step.P_d, step.label))
            if step.crossed:
                return _cf_result(step.P_d, last_ok, n_runs, t0, history)
            last_ok = step
        return _cf_result(None, last_ok, n_runs, t0, history)
    cont = continuation(params, fine, settings, rmap)
    return _cf_result(cont.critical, cont.before_crossing, len(cont.steps), t0,
                      [(st.P_d, st.label) for st in cont.steps])


def _cf_result(critical: float | None, before: StepResult | None, n_runs: int, t0: float,
               history: list[tuple[float, str]]) -> dict[str, Any]:
    return {'critical': critical if critical is not None else math.nan,
            'crossed': critical is not None,
            'label': before.label if before is not None else 'none',
            'P_d_before': before.P_d if before is not None else math.nan,
            'n_runs': n_runs, 'wall': time.perf_counter() - t0, 'history': history}


# ------------------------------------------------------------------ sweeps
def vary_params(flat: Mapping[str, Any], name: str, value: float, fold_index: int = 0
                ) -> dict[str, Any]:
    """Copy of the flat parameters with ``name`` set to ``value``.

    For ``folds.*`` names only entry ``fold_index`` (the studied fold) changes.
    """
    out = dict(flat)
    if name.startswith('folds.'):
        col = list(out[name])
        col[fold_index] = float(value)
        out[name] = col
    else:
        out[name] = float(value)
    return out


def critical_force_task(flat: Mapping[str, Any], settings: Mapping[str, Any],
                        search: Mapping[str, Any]) -> dict[str, Any]:
    """One sweep point (pure, picklable arguments): build/load the map, find the boundary.

    ``flat``: parameters as dotted names (``CapsuleParams.to_flat()``); ``settings``:
    fields of :class:`ContinuationSettings`; ``search``: ``pd_from, pd_to, pd_step,
    coarse_step``.  Returns a dict of plain numbers and strings; an error is
    returned as ``error`` (a sweep is not lost to one bad point).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        params = CapsuleParams.from_flat(flat, strict=True)
        cs = ContinuationSettings(**settings)
        res = critical_force(params, search['pd_from'], search['pd_to'], search['pd_step'], cs,
                             coarse_step=search.get('coarse_step', 0.0))
        res['error'] = ''
    except Exception as exc:  # noqa: BLE001 - reported per task
        res = {'critical': math.nan, 'crossed': False, 'label': 'none', 'P_d_before': math.nan,
               'n_runs': 0, 'history': [], 'error': f'{type(exc).__name__}: {exc}'}
    res['wall'] = time.perf_counter() - t0
    res['cpu'] = time.process_time() - c0   # this process's CPU seconds (map build included)
    return res


@dataclass(frozen=True)
class Task:
    """A call ``fn(*args)`` with a tag carried through to the result."""

    tag: Any
    fn: Callable[..., Any]
    args: tuple


def run_sweep(tasks: Sequence[Task], executor: Executor | None = None,
              progress: Callable[[int, int, Task, Any], None] | None = None) -> list[Any]:
    """Results of ``tasks`` in their order; through ``executor`` if given, else serially.

    ``progress(done, total, task, result)`` is called as each task finishes.
    """
    tasks = list(tasks)
    results: list[Any] = [None] * len(tasks)
    if executor is None:
        for i, task in enumerate(tasks):
            results[i] = task.fn(*task.args)
            if progress:
                progress(i + 1, len(tasks), task, results[i])
        return results
    futures = {executor.submit(task.fn, *task.args): i for i, task in enumerate(tasks)}
    for done, fut in enumerate(as_completed(futures), 1):
        i = futures[fut]
        results[i] = fut.result()
        if progress:
            progress(done, len(tasks), tasks[i], results[i])
    return results


def critical_force_tasks(flat: Mapping[str, Any], name: str, values: Sequence[float],
                         settings: ContinuationSettings, pd_from: float, pd_to: float,
                         pd_step: float, coarse_step: float = 0.0) -> list[Task]:
    """One :class:`Task` of :func:`critical_force_task` per value of parameter ``name``
    (a ``folds.*`` name changes the studied fold, see :func:`studied_fold`)."""
    s = asdict(settings)
    search = {'pd_from': pd_from, 'pd_to': pd_to, 'pd_step': pd_step, 'coarse_step': coarse_step}
    params = CapsuleParams.from_flat(flat)
    index = params.folds.index(studied_fold(params, settings.x0)) if params.folds else 0
    return [Task(float(v), critical_force_task, (vary_params(flat, name, v, index), s, search))
            for v in values]
