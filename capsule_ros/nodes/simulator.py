"""Simulator node ``capsule_simulator``: integrates eqs. (28)-(31) and publishes the state.

A thin adapter over :mod:`capsule_ros.sim`: the engine (:class:`~capsule_ros.sim.engine.SimCore`,
chunked deterministic integration), the force schedule of ``coil/force``
(:class:`~capsule_ros.sim.force_schedule.ForceSchedule`) and the pacing rules
(:class:`~capsule_ros.sim.pacing.Pacer`, :class:`~capsule_ros.sim.pacing.BackPressure`).
This module wires them to parameters, publishers, subscriptions and services; the
integration and publishing run in a loop thread of their own.

Outputs (stamped in simulation time, reliable, volatile, keep last ``history_depth``), one set
per tick of ``publish_rate`` Hz of sim time, in this order: ``capsule/impacts`` (only when events
happened since the last tick), ``capsule/pose``, ``capsule/pitch``, ``capsule/resisting_force``,
``capsule/state``, then ``/clock``.  ``capsule/state`` (sensor_msgs/JointState) holds the
quantities of :data:`~capsule_ros.sim.contract.STATE_NAMES` in ``position`` and the time
derivatives of ``x_c v_c x_m v_m x_r v_r`` in ``velocity``; ``capsule/impacts``
(diagnostic_msgs/DiagnosticArray) one status per switching event (``name`` from
:data:`~capsule_ros.sim.contract.EVENT_NAMES`, values ``t x_c x_r v_r``).

Inputs: ``coil/force`` (WrenchStamped, ``force.x`` = F_e from ``header.stamp`` on) and
``capsule_recorder/progress`` (rosgraph_msgs/Clock, back-pressure; taken by the loop thread
itself from a subscription no executor spins, so a recorder's reports never wake the executor).
Services ``~/pause`` (SetBool), ``~/step`` and ``~/reset`` (Trigger).  See docs/nodes.md.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections import deque
from typing import Any

from ._common import (finite_float, ns_to_time, prepare_environment, process_age, run_node, side_node,
                      stamp_ns)
from .params import declare

prepare_environment()
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from ..model.params import FOLD_KEYS, PARAMETER_SPECS, TABLE1, CapsuleParams, ParameterError  # noqa: E402
from ..sim import contract  # noqa: E402
from ..sim.contract import DERIV_INDEX, EVENT_VALUES, STATE_NAMES  # noqa: E402
from ..sim.engine import NS, Chunk, SimCore, event_name, load_map  # noqa: E402
from ..sim.force_schedule import ForceSchedule  # noqa: E402
from ..sim.pacing import POLICIES, WAIT, BackPressure, Pacer  # noqa: E402
from ._rawmsg import RawTemplate, clock_ns  # noqa: E402
from .markers import MarkerPublisher  # noqa: E402

_T_IMPORTS = process_age()

__all__ = ['Simulator', 'main', 'STATE_NAMES']

NODE_NAME = contract.SIMULATOR_NODE
PHYSICAL = tuple(s.name for s in PARAMETER_SPECS) + FOLD_KEYS
_SPECS = {s.name: s for s in PARAMETER_SPECS}
MAX_RATE = 100_000.0
#: slowest tick rate: a period must stay far inside the integer-nanosecond clock (1e-308 Hz overflowed)
MIN_RATE = 1.0
#: smallest non-zero real-time factor: the wall deadlines must stay representable (1e-308 overflowed)
MIN_RTF = 1e-3
#: a real-time tick later than this [s] re-anchors the schedule instead of catching up: after a
#: shorter stall (a starved process, a handshake or recorder wait) the loop catches up, so the
#: real-time factor over a run stays exact; a longer one (a suspended process) is given up
MAX_LATENESS = 2.0
#: wall seconds without new capsule_recorder/progress while waiting, after which it is not waited for
PROGRESS_STALE = 5.0
#: wait_for_recorder: wall seconds after a recorder appeared after which it is taken as ready even if it
#: does not subscribe to every tick topic (e.g. it records a selection)
RECORDER_GRACE = 5.0
#: defaults of the back-pressure window and the publishers' history (ticks); see docs/nodes.md
DEFAULT_LEAD = 250
DEFAULT_DEPTH = 1000
FORCE_CHANGE = 8   # EventKind.FORCE_CHANGE (checked against the model in the tests); edges are on coil/force
_I_GAMMA = STATE_NAMES.index('gamma')
_I_FX = STATE_NAMES.index('F_x')
_I_FY = STATE_NAMES.index('F_y')
_I_M = STATE_NAMES.index('M')


class Simulator(Node):
    """The ``capsule_simulator`` node; the integration and publishing run in its loop thread."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code = 0
        self._ready = False
        self._startup: dict[str, float | None] = {'imports': _T_IMPORTS}
        self._phys = TABLE1.to_flat()
        self.add_on_set_parameters_callback(self._validate)
        self._declare_parameters()
        try:
            params = CapsuleParams.from_flat(self._phys, strict=True)
        except ParameterError as exc:
            raise ValueError(f'refused parameters: {exc}') from None
        self._ready = True

        # shared between the executor (callbacks) and the loop thread, guarded by _cv
        self._cv = threading.Condition()
        self._paused = False
        self._pause_seen = 0         # pause requests the loop has seen (the reply waits for it)
        self._pause_req = 0
        self._step_req = 0
        self._step_done = 0
        self._reset_req = False
        self._rate_req: float | None = None
        self._physics_gen = 0
        self._physics_ready: tuple[int, CapsuleParams, str, Any] | None = None
        self._stop = False
        self._clock_max_ns = -1      # latest /clock published since start or the last reset
        self._published_ns = -1      # last tick published
        self._late_logged = 0.0
        self.ticks_published = 0
        self.handshake_waits = 0     # times the loop waited for a coil/force horizon
        self._first_tick_wall: float | None = None
        self._last_tick_wall = 0.0
        self.pacer = Pacer(self.rtf, max_lateness=MAX_LATENESS)
        self.backpressure = BackPressure(self.lead, self.bp_policy, stale=PROGRESS_STALE)

        self._init_io()
        # capsule/markers + intestine/folds (marker_rate, marker_force_scale): made with the other
        # publishers, before the map loads, so that a recorder finds them at once
        self.markers = MarkerPublisher(self, params, float(self._x0))
        keeper = None
        if not self.wait_recorder:
            # time zero at once, and again every 0.1 s while the map and the dynamics (numba) load,
            # so that a client sees /clock as soon as discovery has matched it
            self._publish_clock(0)
            self._startup['first /clock'] = process_age()
            keeper = threading.Event()
            threading.Thread(target=self._keep_clock_zero, args=(keeper,), daemon=True).start()
        try:
            t0 = time.perf_counter()
            rmap = load_map(params, self.model)
            self._startup['map'] = process_age()
            self.get_logger().info(f'resistance map ({self.model}) ready in {time.perf_counter() - t0:.2f} s')
            self.core = SimCore(params, self.model, rmap, float(self._x0), float(self._rate))
            self._startup['dynamics'] = process_age()
        finally:
            if keeper is not None:
                keeper.set()
        self.schedule = ForceSchedule()
        self.schedule.reset(0 if self.sync else None)
        self.add_post_set_parameters_callback(self._applied)
        self._thread = threading.Thread(target=self._loop_guarded, name='capsule_sim_loop', daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        for s in PARAMETER_SPECS:
            self._phys[s.name] = declare(self, s.name, float(s.default), f'{s.doc} [{s.unit}]', lo=s.lo, hi=s.hi,
                                         extra='' if not s.lo_open else f'> {s.lo}')
        fold_doc = {'folds.position': 'fold centres x_b [m], eq. (1)', 'folds.height': 'fold heights h [m], eq. (1)',
                    'folds.half_width': 'fold half-widths w [m], eq. (1)'}
        for key in FOLD_KEYS:
            self._phys[key] = list(declare(self, key, [float(v) for v in TABLE1.to_flat()[key]], fold_doc[key]))
        self.model = declare(self, 'contact_model', 'G', '"G" (Analytical-G, with pitch) or "T" (translation only)')
        self._x0 = declare(self, 'initial_position', 0.0, 'x_c at t = 0 (head-centre) [m]', lo=-10.0, hi=10.0)
        self._rate = declare(self, 'publish_rate', 1000.0, 'ticks per second of simulation time [Hz]',
                             lo=MIN_RATE, hi=MAX_RATE)
        self.rtf = declare(self, 'real_time_factor', 1.0, 'sim seconds per wall second; 0 = as fast as possible',
                           lo=0.0, hi=1e6, extra=f'0 or >= {MIN_RTF}')
        self.sync = declare(self, 'coil_sync', True,
                            'handshake: never integrate past the latest coil/force stamp (false: plain force input)')
        self.depth = declare(self, 'history_depth', DEFAULT_DEPTH,
                             'keep-last depth of the per-tick publishers (>= recorder_lead)', lo=1, hi=100_000,
                             integer=True, read_only=True)
        self.lead = declare(self, 'recorder_lead', DEFAULT_LEAD,
                            'back-pressure window: ticks the simulator may publish ahead of '
                            'capsule_recorder/progress (0: off; at most history_depth)', lo=0, hi=100_000,
                            integer=True)
        self.bp_policy = declare(self, 'backpressure', WAIT,
                                 'when the recorder cannot keep up: "wait" (slow down, lose nothing) or '
                                 '"drop" (keep real time; the recorder drops and counts what it missed)',
                                 extra=' | '.join(POLICIES))
        self.wait_recorder = declare(self, 'wait_for_recorder', False,
                                     'hold at time zero until a recorder is up and subscribed')
        self.end_time = declare(self, 'end_time', 0.0, 'stop and exit at this sim time [s] (0: run forever)',
                                lo=0.0, hi=1e9)
        self.rt_priority = declare(self, 'realtime_priority', 0,
                                   'SCHED_FIFO priority of the loop thread while real_time_factor > 0 '
                                   '(needs CAP_SYS_NICE; 0: normal scheduling)', lo=0, hi=99, integer=True)
        self._rt_policy_applied = -1   # unknown: the loop thread sets its policy on its first tick

    def _validate(self, params: list[Any]) -> SetParametersResult:
        changed = dict(self._phys)
        touched = False
        for p in params:
            try:
                if p.name in _SPECS:
                    changed[p.name] = _SPECS[p.name].check(p.value)
                    touched = True
                elif p.name in FOLD_KEYS:
                    vals = list(p.value)
                    for v in vals:
                        if finite_float(v) is None:
                            raise ParameterError(f'{p.name} must hold finite numbers, got {v!r}')
                    changed[p.name] = [float(v) for v in vals]
                    touched = True
                elif p.name == 'contact_model':
                    if p.value not in ('G', 'T'):
                        raise ParameterError(f'contact_model must be "G" or "T", got {p.value!r}')
                elif p.name == 'publish_rate':
                    v = finite_float(p.value)
                    if v is None or not MIN_RATE <= v <= MAX_RATE:
                        raise ParameterError(f'publish_rate must be in [{MIN_RATE:g}, {MAX_RATE:g}] Hz, '
                                             f'got {p.value!r}')
                elif p.name == 'real_time_factor' and finite_float(p.value) is not None \
                        and 0.0 < p.value < MIN_RTF:
                    raise ParameterError(f'real_time_factor must be 0 (as fast as possible) or >= {MIN_RTF:g}, '
                                         f'got {p.value!r}')
                elif p.name in ('real_time_factor', 'end_time', 'initial_position'):
                    v = finite_float(p.value)
                    if v is None or (p.name != 'initial_position' and v < 0.0):
                        raise ParameterError(f'{p.name} must be a finite number >= 0, got {p.value!r}')
                elif p.name == 'backpressure':
                    if p.value not in POLICIES:
                        raise ParameterError(f'backpressure must be one of {", ".join(POLICIES)}, got {p.value!r}')
                elif p.name == 'recorder_lead':
                    depth = getattr(self, 'depth', None)
                    if depth is not None and p.value > depth:
                        raise ParameterError(f'recorder_lead {p.value} is more than history_depth {depth}: '
                                             'ticks in the window could be overwritten before the recorder '
                                             'takes them')
            except ParameterError as exc:
                self.get_logger().warning(f'parameter {p.name}: refused value {p.value!r} ({exc})')
                return SetParametersResult(successful=False, reason=str(exc))
        if touched and self._ready:
            try:
                CapsuleParams.from_flat(changed, strict=True)
            except ParameterError as exc:
                self.get_logger().warning(f'parameters {", ".join(p.name for p in params)}: refused ({exc})')
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _applied(self, params: list[Any]) -> None:
        rebuild = False
        for p in params:
            if p.name in PHYSICAL:
                self._phys[p.name] = p.value if p.name in _SPECS else list(p.value)
                rebuild = True
            elif p.name == 'contact_model':
                self.model = p.value
                rebuild = True
            elif p.name == 'publish_rate':
                with self._cv:
                    self._rate_req = float(p.value)
            elif p.name == 'real_time_factor':
                with self._cv:
                    self.rtf = float(p.value)
                    self.pacer.set_rtf(self.rtf)
            elif p.name == 'coil_sync':
                with self._cv:
                    self.sync = bool(p.value)
                    if not self.sync:
                        self.schedule.epoch_ns = None   # plain input: take every message
            elif p.name == 'recorder_lead':
                with self._cv:
                    self.backpressure.lead = self.lead = int(p.value)
            elif p.name == 'backpressure':
                with self._cv:
                    self.backpressure.policy = self.bp_policy = str(p.value)
            elif p.name == 'end_time':
                self.end_time = float(p.value)
            elif p.name == 'realtime_priority':
                self.rt_priority = int(p.value)
            elif p.name == 'initial_position':
                self.core.initial_position = float(p.value)
                self.get_logger().info('initial_position applies at the next reset')
        if rebuild:
            self._physics_gen += 1
            gen, flat, model = self._physics_gen, dict(self._phys), self.model
            threading.Thread(target=self._build_physics, args=(gen, flat, model), daemon=True).start()
        with self._cv:
            self._cv.notify_all()

    def _build_physics(self, gen: int, flat: dict[str, Any], model: str) -> None:
        try:
            params = CapsuleParams.from_flat(flat, strict=True)
            rmap = load_map(params, model)
        except Exception as exc:  # noqa: BLE001 - keep the old physics, say why
            self.get_logger().error(f'could not rebuild the resistance map: {exc}; keeping the old parameters')
            return
        with self._cv:
            if gen == self._physics_gen:
                self._physics_ready = (gen, params, model, rmap)
                self._cv.notify_all()

    def _keep_clock_zero(self, done: threading.Event) -> None:
        while not done.wait(0.1):
            self._publish_clock(0)

    # ------------------------------------------------------------------ ROS I/O
    def _init_io(self) -> None:
        subs = MutuallyExclusiveCallbackGroup()
        srvs = MutuallyExclusiveCallbackGroup()
        q = self.depth
        self.pub_clock = self.create_publisher(Clock, contract.CLOCK, q)
        self.pub_pose = self.create_publisher(PoseStamped, contract.POSE, q)
        self.pub_pitch = self.create_publisher(Float64, contract.PITCH, q)
        self.pub_wrench = self.create_publisher(WrenchStamped, contract.RESISTING_FORCE, q)
        self.pub_state = self.create_publisher(JointState, contract.STATE, q)
        self.pub_events = self.create_publisher(DiagnosticArray, contract.IMPACTS, q)
        # deeper than the driver's edges ahead (max_ahead), so none is lost while the executor is busy
        self.create_subscription(WrenchStamped, contract.COIL_FORCE, self._on_force, 100, callback_group=subs)
        # progress: only the latest report matters (depth 1); the loop thread takes it itself
        self._progress_node = side_node(self, 'progress')
        self._progress_sub = self._progress_node.create_subscription(
            Clock, contract.RECORDER_PROGRESS, _never_called, QoSProfile(depth=1), raw=True)
        self.create_service(SetBool, '~/pause', self._srv_pause, callback_group=srvs)
        self.create_service(Trigger, '~/step', self._srv_step, callback_group=srvs)
        self.create_service(Trigger, '~/reset', self._srv_reset, callback_group=srvs)
        # serialized templates (see _rawmsg): one struct.pack per message and tick
        stamp = [('header.stamp.sec', 'i'), ('header.stamp.nanosec', 'I')]
        self.t_clock = RawTemplate(Clock(), [('clock.sec', 'i'), ('clock.nanosec', 'I')])
        pose = PoseStamped()
        pose.header.frame_id = contract.WORLD_FRAME
        self.t_pose = RawTemplate(pose, stamp + [('pose.position.x', 'd'), ('pose.position.z', 'd'),
                                                 ('pose.orientation.y', 'd'), ('pose.orientation.w', 'd')])
        self.t_pitch = RawTemplate(Float64(), [('data', 'd')])
        wrench = WrenchStamped()
        wrench.header.frame_id = contract.WORLD_FRAME
        self.t_wrench = RawTemplate(wrench, stamp + [('wrench.force.x', 'd'), ('wrench.force.z', 'd'),
                                                     ('wrench.torque.y', 'd')])
        js = JointState()
        js.header.frame_id = contract.WORLD_FRAME
        js.name = list(STATE_NAMES)
        js.position = [0.0] * len(STATE_NAMES)
        js.velocity = [0.0] * len(STATE_NAMES)
        js.effort = [0.0] * len(STATE_NAMES)
        self.t_state = RawTemplate(js, stamp + [(f'position[{k}]', 'd') for k in range(len(STATE_NAMES))]
                                   + [(f'velocity[{k}]', 'd') for k in DERIV_INDEX])
        self._pending_events: deque = deque()

    def _on_force(self, msg: WrenchStamped) -> None:
        value = finite_float(msg.wrench.force.x)
        stamp = stamp_ns(msg.header.stamp)
        if value is None or abs(value) > 1e3:
            self.get_logger().warning(f'coil/force: refused force.x = {msg.wrench.force.x!r} N '
                                      f'(stamp {stamp * 1e-9:.9f} s): must be finite, |F_e| <= 1000 N')
            return
        with self._cv:
            status = self.schedule.receive(stamp, value, self.core.t_ns)
            self._cv.notify_all()
        if status == 'late':
            n = self.schedule.late_count
            if n == 1 or time.monotonic() - self._late_logged > 1.0:
                self._late_logged = time.monotonic()
                self.get_logger().warning(
                    f'coil/force: stamp {stamp * 1e-9:.9f} s is before the simulation time '
                    f'{self.core.t_ns * 1e-9:.9f} s: applied at once ({n} late message(s) so far)')

    def _take_progress(self, now: float) -> None:
        """Loop thread: the latest capsule_recorder/progress, if one came since the last take."""
        handle = self._progress_sub.handle
        latest = None
        with handle:
            while (got := handle.take_message(Clock, True)) is not None:
                latest = got[0]
        if latest is not None:
            self.backpressure.report(clock_ns(latest), now, self._clock_max_ns)

    def _recorder_ready(self) -> bool:
        """A recorder publishes progress, and it (or its helper node) subscribes to every tick topic."""
        recorders = {(i.node_namespace, i.node_name)
                     for i in self.get_publishers_info_by_topic(contract.RECORDER_PROGRESS)}
        if not recorders:
            return False

        def by_recorder(topic: str) -> bool:
            return any(ns == i.node_namespace and i.node_name.startswith(name)
                       for i in self.get_subscriptions_info_by_topic(topic) for ns, name in recorders)

        if all(by_recorder(p.topic_name) for p in
               (self.pub_clock, self.pub_pose, self.pub_pitch, self.pub_wrench, self.pub_state,
                self.markers.pub)):   # the recorder records the markers too
            return True
        first = getattr(self, '_recorder_first_seen', None)
        if first is None:
            self._recorder_first_seen = time.monotonic()
            return False
        return time.monotonic() - first > RECORDER_GRACE

    # ------------------------------------------------------------------ services
    def _srv_pause(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        with self._cv:
            self._paused = bool(req.data)
            self._pause_req += 1
            target = self._pause_req
            self.pacer.reanchor()
            self._cv.notify_all()
            if req.data:   # the reply names the last tick published: the loop has stopped after it
                self._cv.wait_for(lambda: self._pause_seen >= target or self._stop or not self._thread.is_alive(),
                                  timeout=5.0)
            t = self._published_ns
        res.success = True
        res.message = f'{"paused" if req.data else "running"} at t = {max(t, 0) * 1e-9:.9f} s'
        return res

    def _srv_step(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self._cv:
            if not self._paused:
                res.success = False
                res.message = 'step needs the simulation paused (call ~/pause with true first)'
                return res
            self._step_req += 1
            target = self._step_req
            self._cv.notify_all()
            ok = self._cv.wait_for(lambda: self._step_done >= target or self._stop, timeout=10.0)
            t = self._published_ns
        res.success = bool(ok and not self._stop)
        res.message = f't = {t * 1e-9:.9f} s' if res.success else 'step did not complete (waiting for coil/force?)'
        return res

    def _srv_reset(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self._cv:
            self._reset_req = True
            self._cv.notify_all()
            ok = self._cv.wait_for(lambda: not self._reset_req or self._stop, timeout=10.0)
        res.success = bool(ok)
        res.message = 'reset to the initial state, t = 0' if ok else 'reset did not complete'
        return res

    # ------------------------------------------------------------------ loop thread
    def _loop_guarded(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # noqa: BLE001
            if not self._stop and self.context.ok():
                self.get_logger().fatal(f'simulation loop stopped: {exc!r}')
                self.exit_code = 1
                self.context.try_shutdown()

    def _wait(self, timeout: float) -> None:
        with self._cv:
            if not self._stop:
                self._cv.wait(timeout)

    def _loop(self) -> None:
        chunk: Chunk | None = None
        need_initial = True
        blocked_since: float | None = None
        last_clock_repeat = 0.0
        end_reported = False
        next_graph_check = 0.0
        if self.wait_recorder:
            self.get_logger().info('waiting for a recorder (wait_for_recorder true)')
            while not self._stop and not self._recorder_ready():
                with self._cv:
                    self._pause_seen = self._pause_req   # nothing is published while waiting
                    self._cv.notify_all()
                self._wait(0.05)
            self.get_logger().info('recorder is up')
        self.backpressure.reset(time.perf_counter())
        if self.wait_recorder:   # time zero once the recorder listens; tick 0 follows when F_e(0) is known
            self._publish_clock(0)
            self._startup['first /clock'] = process_age()
        self._report_startup()
        while not self._stop:
            # --- requests from the services / parameters ---------------------------
            with self._cv:
                if self._reset_req:
                    self._reset_run()
                    chunk, need_initial, end_reported = None, True, False
                buffer_empty = chunk is None or chunk.pos >= len(chunk)
                if buffer_empty and self._physics_ready is not None:
                    _, params, model, rmap = self._physics_ready
                    self._physics_ready = None
                    self.core.swap(params, model, rmap)
                    self.markers.set_params(params)   # new shapes, intestine/folds again
                    self.get_logger().info(f'new physical parameters in effect from t = {self.core.t_ns * 1e-9:.6f} s')
                if buffer_empty and self._rate_req is not None:
                    self.core.set_rate(self._rate_req)
                    self._rate_req = None
                paused, stepping = self._paused, self._step_req > self._step_done
                sync = self.sync
                if self._pause_seen != self._pause_req:
                    self._pause_seen = self._pause_req   # nothing is published between here and the wait
                    self._cv.notify_all()
            now = time.perf_counter()
            if now >= next_graph_check:   # is a recorder there? (cheap; twice a second)
                next_graph_check = now + 0.5
                self.backpressure.recorder_present(self._progress_sub.get_publisher_count() > 0, now)
            if paused and not stepping and not need_initial:
                self._wait(0.1)
                continue
            # --- the next tick to publish ------------------------------------------
            if need_initial:
                with self._cv:
                    known = not sync or not self.schedule.waiting_epoch
                    if known:
                        chunk = self.core.initial_chunk(self.schedule)
                if not known:
                    blocked_since, last_clock_repeat = self._blocked(blocked_since, last_clock_repeat)
                    continue
                need_initial = False
            elif chunk is None or chunk.pos >= len(chunk):
                end_ns = round(self.end_time * NS) if self.end_time > 0.0 else None
                chunk, status = self._advance(sync, end_ns)
                if status == 'end':
                    if not end_reported:
                        end_reported = True
                        self._finish(end_ns)
                    self._wait(0.1)
                    continue
                if status == 'blocked':
                    blocked_since, last_clock_repeat = self._blocked(blocked_since, last_clock_repeat)
                    continue
                if chunk is None or len(chunk) == 0:
                    continue
            blocked_since = None
            t_ns = int(chunk.ticks_ns[chunk.pos])
            # --- back-pressure from the recorder -----------------------------------
            if not self._may_publish(t_ns, now):
                continue
            # --- real-time pacing (absolute deadlines) -----------------------------
            want = self.rt_priority if self.rtf > 0.0 else 0
            if want != self._rt_policy_applied:
                self._set_priority(want)
            if not stepping:
                delay = self.pacer.delay(t_ns, time.perf_counter())
                if delay > 0.005:
                    self._wait(delay - 0.003)   # long waits stay responsive to pause/reset
                    continue
                if delay > 0.0:
                    time.sleep(delay)
            self._publish_tick(chunk, chunk.pos)
            done = time.perf_counter()
            self.pacer.published(t_ns, done)
            report = self.backpressure.keep_up(t_ns, done, self.rtf)
            if report is not None:
                self.get_logger().warning(report.message(contract.RECORDER_NODE, self.bp_policy))
            chunk.pos += 1
            if stepping:
                with self._cv:
                    self._step_done += 1
                    self.pacer.reanchor()
                    self._cv.notify_all()

    def _reset_run(self) -> None:
        """Under _cv: back to the initial state at t = 0 (a new epoch)."""
        self.core.reset()
        self.schedule.reset(0 if self.sync else None)
        self._pending_events.clear()
        self.backpressure.reset(time.perf_counter())
        self._published_ns = -1
        self._clock_max_ns = -1
        self._reset_req = False
        self.pacer.reanchor()
        self._publish_clock(0)
        self._cv.notify_all()
        self.get_logger().info('reset: initial state, t = 0')

    def _advance(self, sync: bool, end_ns: int | None) -> tuple[Chunk | None, str]:
        """The next chunk: (chunk, 'ok'), (None, 'blocked') waiting for coil/force, (None, 'end')."""
        with self._cv:
            b = self.core.next_boundary(self.schedule, sync, end_ns)
            if b is None:
                ended = end_ns is not None and self.core.t_ns >= end_ns
                return None, 'end' if ended else 'blocked'
            try:
                chunk = self.core.advance(self.schedule, b)
            except (RuntimeError, ValueError) as exc:   # DynamicsError is a RuntimeError
                self.get_logger().error(
                    f'integration failed at t = {self.core.t_ns * 1e-9:.9f} s: {exc}; paused '
                    '(change parameters or call ~/reset, then resume)')
                self._paused = True
                return None, 'ok'
            self._pending_events.extend(e for e in chunk.events if e['kind'] != FORCE_CHANGE)
        return chunk, 'ok'

    def _may_publish(self, t_ns: int, now: float) -> bool:
        """Back-pressure: inside the window of the recorder's latest progress (else wait a little)."""
        period = NS / self.core.grid.rate
        bp = self.backpressure
        if bp.allows(t_ns, period, now):
            return True
        self._take_progress(now)
        if bp.allows(t_ns, period, time.perf_counter()):
            return True
        self._wait(0.002)   # real-time mode catches up afterwards (up to MAX_LATENESS late)
        return False

    def _set_priority(self, prio: int) -> None:
        """SCHED_FIFO for this (loop) thread in real-time mode; never while running as fast as possible."""
        self._rt_policy_applied = prio
        try:
            if prio > 0:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            else:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError) as exc:
            self.get_logger().warning(f'realtime_priority {prio}: cannot change the scheduling ({exc})')

    def _blocked(self, since: float | None, last_repeat: float) -> tuple[float, float]:
        """Waiting for coil/force (handshake); repeat /clock so that a driver (and clients) can follow.

        At time zero before the first tick, without a recorder to keep tidy, /clock 0 is repeated
        every 0.1 s (clients that started with us see time zero at once); otherwise once a second
        after the first second of waiting.
        """
        now = time.monotonic()
        if since is None:
            since = now
            self.handshake_waits += 1
        at_zero = self._published_ns < 0 and not self.wait_recorder
        if at_zero and now - last_repeat > 0.1 or now - since > 1.0 and now - last_repeat > 1.0:
            last_repeat = now
            self._publish_clock(max(self._published_ns, 0))
            if now - since > 3.0:
                self.get_logger().warning(
                    f'waiting for coil/force beyond t = {self.core.t_ns * 1e-9:.6f} s (coil_sync is true: is '
                    'coil_driver running? set coil_sync false for a plain force publisher)',
                    throttle_duration_sec=10.0)
        self._wait(0.05)
        return since, last_repeat

    def _finish(self, end_ns: int) -> None:
        """end_time reached: wait (<= 10 s) until the recorder has taken the last tick and every
        subscriber has every message (DDS may still be re-sending some), then exit 0."""
        self.get_logger().info(f'end_time {end_ns * 1e-9:g} s reached')
        deadline = time.monotonic() + 10.0
        while not self._stop and time.monotonic() < deadline:
            self._take_progress(time.perf_counter())
            if self.backpressure.caught_up(self._published_ns):
                break
            with self._cv:
                self._pause_seen = self._pause_req   # nothing is published any more
                self._cv.notify_all()
            self._wait(0.01)
        self._flush_publishers(max(1.0, deadline - time.monotonic()))
        self.exit_code = 0
        self.context.try_shutdown()

    def _flush_publishers(self, timeout: float) -> bool:
        """Wait (<= ``timeout`` s) until every reliable subscriber acknowledged every tick published.

        The recorder's progress follows ``/clock``; a message of another topic that the transport
        dropped is re-sent only while this process lives, so exiting must wait for it."""
        from rclpy.duration import Duration
        end = time.monotonic() + timeout
        ok = True
        for pub in (self.pub_pose, self.pub_pitch, self.pub_wrench, self.pub_state, self.pub_events, self.pub_clock):
            rest = end - time.monotonic()
            try:
                ok = pub.wait_for_all_acked(Duration(seconds=max(rest, 0.0))) and ok
            except Exception:  # noqa: BLE001 - shutting down
                return False
        return ok

    def _report_startup(self) -> None:
        self._startup['loop'] = process_age()
        parts = ', '.join(f'{k} {v:.2f}' for k, v in self._startup.items() if v is not None)
        self.get_logger().info(f'start-up (s after process start): {parts}')

    # ------------------------------------------------------------------ publishing
    def _publish_clock(self, t_ns: int) -> None:
        if t_ns > self._clock_max_ns:
            self._clock_max_ns = t_ns
        sec, nsec = divmod(t_ns, NS)
        self.pub_clock.publish(self.t_clock.pack(sec, nsec))

    def _publish_tick(self, chunk: Chunk, i: int) -> None:
        """Everything of tick ``i`` of ``chunk``: events, pose, pitch, resisting force, state, /clock."""
        t_ns = int(chunk.ticks_ns[i])
        sec, nsec = divmod(t_ns, NS)
        events = self._pending_events
        if events and events[0]['t'] <= t_ns * 1e-9:
            arr = DiagnosticArray()
            ns_to_time(t_ns, arr.header.stamp)
            while events and events[0]['t'] <= t_ns * 1e-9:
                e = events.popleft()
                name = event_name(e['kind'])
                st = DiagnosticStatus(level=DiagnosticStatus.OK, name=name, hardware_id=contract.CAPSULE_FRAME,
                                      message=f'{name} at t = {float(e["t"])!r} s')
                st.values = [KeyValue(key=k, value=repr(float(e[k]))) for k in EVENT_VALUES]
                arr.status.append(st)
            self.pub_events.publish(arr)
        if chunk.rows is None:
            chunk.rows = chunk.values.tolist()
            chunk.pose_rows = chunk.pose.tolist()
        row = chunk.rows[i]
        x, z, qy, qw = chunk.pose_rows[i]
        self.pub_pose.publish(self.t_pose.pack(sec, nsec, x, z, qy, qw))
        self.pub_pitch.publish(self.t_pitch.pack(row[_I_GAMMA]))
        # eq. (25) F_x, F_y; eq. (26): M is about -y, so torque.y = -M
        self.pub_wrench.publish(self.t_wrench.pack(sec, nsec, row[_I_FX], row[_I_FY], -row[_I_M]))
        self.pub_state.publish(self.t_state.pack(sec, nsec, *row))
        self.markers.publish(t_ns, row)   # rate-limited to marker_rate
        if t_ns > self._clock_max_ns:
            self._clock_max_ns = t_ns
        self.pub_clock.publish(self.t_clock.pack(sec, nsec))
        self._published_ns = t_ns
        self.ticks_published += 1
        self._last_tick_wall = time.perf_counter()
        if self._first_tick_wall is None:
            self._first_tick_wall = self._last_tick_wall

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)
        if self.context.ok():   # Ctrl-C: what is still being re-sent reaches the recorder
            self._flush_publishers(2.0)
        try:
            self._progress_node.destroy_node()
        except Exception:  # noqa: BLE001 - shutting down
            pass
        if self._first_tick_wall is not None:
            wall = self._last_tick_wall - self._first_tick_wall   # first to last tick published
            t = max(self._published_ns, 0) * 1e-9
            waited = self.backpressure.waited
            print(f'[capsule_simulator] published {self.ticks_published} ticks, t = {t:.6f} s in {wall:.3f} s wall '
                  f'(mean real-time factor {t / wall if wall > 0 else 0.0:.3f}), x_c = {self.core.state.x_c:.6g} m, '
                  f'late coil/force messages: {self.schedule.late_count}, handshake waits: {self.handshake_waits}, '
                  f'real-time overruns: {self.pacer.overruns}, waited for the recorder {waited:.3f} s '
                  f'({100 * waited / wall if wall > 0 else 0.0:.0f} % of the wall time)', file=sys.stderr, flush=True)
        if self.pacer.lateness:
            import numpy as np
            late = np.abs(np.asarray(self.pacer.lateness)) * 1e3
            print(f'[capsule_simulator] real-time tick lateness (publish done - deadline) over {len(late)} ticks: '
                  f'p50 {np.percentile(late, 50):.3f} ms, p99 {np.percentile(late, 99):.3f} ms, '
                  f'max {late.max():.3f} ms', file=sys.stderr, flush=True)


def _never_called(msg: Any) -> None:  # pragma: no cover - the loop thread takes progress itself
    pass


def main(args: list[str] | None = None) -> int:
    return run_node(Simulator, args, executor_factory=lambda: MultiThreadedExecutor(num_threads=2))


if __name__ == '__main__':
    sys.exit(main())
