"""Lockstep control over real DDS (issue K): the same states bit for bit at any speed, the same run
whichever node starts first, the faults of a controller (silent, dead, repeated, not pending,
refused values, two of them), pause/step/reset in lockstep, and the example controller of
docs/nodes.md run exactly as printed there.

The test process itself plays the controller where a fault is wanted: it subscribes to
``capsule/control_state`` and answers (or not) on ``coil/command``.
"""
from __future__ import annotations

import re
import signal
import sys
from pathlib import Path

import pytest
from helpers import Probe, fresh_domain_id, ros_env, stamp_ns, start_node, wait_until

from capsule_ros.sim.contract import COIL_COMMAND, CONTROL_STATE, STATE_NAMES

ROOT = Path(__file__).resolve().parent.parent
NS = 1_000_000_000
MS = 1_000_000
TWO_FOLDS = ROOT / 'config' / 'two_folds.yaml'
I_XC, I_FE = STATE_NAMES.index('x_c'), STATE_NAMES.index('F_e')


def recorded_states(path: Path, until_ns: int) -> list[tuple]:
    """Every capsule/state of a recording up to ``until_ns`` (read by rosbags, an independent reader)."""
    from rosbags.highlevel import AnyReader
    out = []
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == '/capsule/state']
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            t = m.header.stamp.sec * NS + m.header.stamp.nanosec
            if t <= until_ns:
                out.append((t, tuple(m.position), tuple(m.velocity)))
    return sorted(out)


# --------------------------------------------------------------------------- same result, bit for bit
def test_the_fold_climber_in_lockstep_gives_the_same_states_at_any_speed(capsule_sim):
    """Fig. 6 set-up, the fold climber in lockstep, recorded: as fast as possible and in real time,
    every field of every capsule/state up to 6 s is the same (the climber raised the drive by then)."""
    until = 6 * NS
    runs = []
    for rtf in (0.0, 1.0):
        run = capsule_sim(TWO_FOLDS, lockstep=True, real_time_factor=rtf)
        run.start_controller('fold_climber', {'max_speed': 0.02})
        run.run_until(lambda s: s['t'] >= until * 1e-9 + 0.05, sim_time=30.0, wall_timeout=300.0)
        run.close()   # the recorder stops last: it has everything published
        runs.append(recorded_states(run.recording, until))
    fast, real = runs
    assert len(fast) == until // MS + 1, f'{len(fast)} states recorded of {until // MS + 1}'
    assert fast == real, 'the lockstep run differs between real_time_factor 0 and 1'
    f_e = {row[1][I_FE] for row in fast}
    assert max(f_e) > 0.015, 'the climber never raised the drive: nothing was compared'


# --------------------------------------------------------------------------- start order
def _run_in_order(tmp_path, first: str, lockstep: bool, tag: str) -> list[tuple]:
    """Simulator and coil driver (+ the climber in lockstep) started in the given order; the probe
    collects every state (it plays the recorder: back-pressure), to 2 s of simulation."""
    from sensor_msgs.msg import JointState
    domain = fresh_domain_id()
    env = ros_env(domain)
    probe = Probe(f'order_{tag}', domain)
    procs = []
    try:
        states = probe.collect('capsule/state', JointState,
                               keep=lambda m: (stamp_ns(m), tuple(m.position)), stamp=stamp_ns)
        probe.backpressure([states])
        # the simulator takes the probe for its recorder before time runs: without it, a run that
        # started before it had matched the probe ran free and was over before a state reached it
        probe.listen_like_the_recorder()
        sim_params = {'real_time_factor': 0.0, 'folds.height': [0.00202], 'end_time': 2.0,
                      'wait_for_recorder': True}
        drv_params = {'amplitude': 0.015, 'duty_cycle': 0.5}
        if lockstep:
            sim_params['lockstep'] = drv_params['lockstep'] = True
            drv_params['amplitude'] = 0.0

        def sim():
            procs.append(start_node('simulator', log_dir=tmp_path / tag, params=sim_params, env=env))

        def drv():
            procs.append(start_node('coil_driver', log_dir=tmp_path / tag, params=drv_params, env=env))
        if first == 'simulator':
            sim()
            probe.wait_for_publishers('/clock', 1, timeout=60)
            drv()
        else:
            drv()
            probe.wait_for_node('coil_driver', timeout=60)
            sim()
        if lockstep:
            procs.append(start_node('fold_climber', log_dir=tmp_path / tag, params_file=None,
                                    params={'lockstep': True}, env=env))
        simulator = next(p for p in procs if p.name == 'simulator')
        wait_until(lambda: not simulator.alive(), 180, 'the simulator to reach end_time and exit')
        assert simulator.returncode == 0, simulator.output()[-3000:]
        assert 'applied at once' not in simulator.output()
        return sorted(set(states.snapshot()))
    finally:
        for p in procs:
            p.stop()
        probe.close()


@pytest.mark.usefixtures('private_map_cache')
@pytest.mark.parametrize('lockstep', [False, True], ids=['plain', 'lockstep'])
def test_the_order_in_which_the_nodes_start_does_not_change_the_run(tmp_path, lockstep):
    """Issue K: the coil driver started before the simulator (which builds its map cold here, so
    the driver re-sends its wave from 0 while the simulator loads) gave 8-60 'late' edges applied
    at once and x_c = 47 m instead of 8 mm.  Either order now gives the same states."""
    a = dict(_run_in_order(tmp_path, 'simulator', lockstep, f'sim_first_{lockstep}'))
    b = dict(_run_in_order(tmp_path, 'coil_driver', lockstep, f'driver_first_{lockstep}'))
    # the probe may match the simulator a few ticks after it started (a fast start with the driver
    # up first): the ticks both runs have are compared, and they must be nearly all, the end included
    common = sorted(set(a) & set(b))
    assert len(common) >= 1900 and common[-1] == 2 * NS, f'only {len(common)} ticks in both runs'
    assert all(a[t] == b[t] for t in common), 'the run depends on which node started first'
    assert abs(a[common[-1]][I_XC]) < 0.05, f'x_c = {a[common[-1]][I_XC]} m: the force ran away'


# --------------------------------------------------------------------------- the test as the controller
class Controller:
    """The test's own lockstep controller: sees every control state, answers on demand."""

    def __init__(self, run) -> None:
        from sensor_msgs.msg import JointState
        self.run, self.JointState = run, JointState
        self.states = run.probe.collect(CONTROL_STATE, JointState,
                                        keep=lambda m: (stamp_ns(m), m.position[I_XC]), stamp=stamp_ns)
        self.pub = run.probe.publisher(COIL_COMMAND, JointState, 100)
        wait_until(lambda: self.pub.get_subscription_count() >= 1, 60, 'the coil driver subscribing coil/command')

    def answer(self, t_ns: int, **values: float) -> None:
        m = self.JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, NS)
        m.name, m.position = list(values), [float(v) for v in values.values()]
        self.pub.publish(m)

    def send(self, t_ns: int, names, positions) -> None:
        m = self.JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, NS)
        m.name, m.position = list(names), list(positions)
        self.pub.publish(m)

    def wait_state(self, t_ns: int, timeout: float = 60.0, count: int = 1) -> None:
        self.states.wait_for(lambda items: sum(1 for t, _ in items if t == t_ns) >= count, timeout,
                             f'{count} control state(s) at t = {t_ns * 1e-9} s')

    def answer_until(self, t_ns: int, next_ns: int, **values: float) -> None:
        """Answer ``t_ns`` (again every 0.25 s: a message may precede the driver's match) until the
        control state of ``next_ns`` arrives."""
        self.run.probe.publish_until(self.pub, self._msg(t_ns, values),
                                     lambda: any(t == next_ns for t, _ in self.states.snapshot()), 60,
                                     f'time to reach {next_ns * 1e-9} s')

    def _msg(self, t_ns, values):
        m = self.JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, NS)
        m.name, m.position = list(values), [float(v) for v in values.values()]
        return m


def driver_log(run) -> str:
    return run.coil_driver.output()


def test_a_silent_controller_is_named_and_time_waits_for_it(capsule_sim):
    run = capsule_sim(record=False, lockstep=True)
    ctl = Controller(run)
    run.probe.set_parameters('coil_driver', {'lockstep_timeout': 0.3})
    ctl.wait_state(0, count=3)   # republished while unanswered (every 0.1 s)
    wait_until(lambda: 'no answer on coil/command to the control instant t = 0.000000 s' in driver_log(run), 60,
               'the coil driver naming the silent controller')
    assert max(t for t, _ in ctl.states.snapshot()) == 0, 'time did not wait'
    assert all(s['t'] == 0.0 for s in run.history())
    # a stamp that is no pending instant, a malformed message: refused by name, not an answer
    ctl.answer(50 * MS, amplitude=0.02)
    ctl.send(0, ['gain'], [1.0])
    ctl.send(0, ['amplitude', 'duty_cycle'], [0.02])
    wait_until(lambda: 'not a pending control instant' in driver_log(run) and "unknown name 'gain'" in
               driver_log(run) and '1 position value' in driver_log(run), 30, 'the refusals')
    assert max(t for t, _ in ctl.states.snapshot()) == 0
    # an answer with a refused value: the instant is answered, the bad value named, the good one taken
    ctl.answer_until(0, 10 * MS, amplitude=float('nan'), duty_cycle=0.3)
    wait_until(lambda: 'refused amplitude = nan' in driver_log(run), 30, 'the refused value named')
    assert run.probe.get_parameters('coil_driver', ['amplitude', 'duty_cycle']) == [0.0, 0.3]
    # two controllers: the first answer counts, a different second one is named and ignored
    ctl.answer(10 * MS, amplitude=0.02)
    ctl.answer(10 * MS, amplitude=0.03)
    ctl.wait_state(20 * MS)
    wait_until(lambda: 'different second answer to the control instant t = 0.010000 s' in driver_log(run), 30,
               'the second answer named')
    assert run.probe.get_parameters('coil_driver', ['amplitude']) == [0.02]
    # the run goes on with the last command after the time-out when told so
    run.probe.set_parameters('coil_driver', {'lockstep_policy': 'continue'})
    ctl.wait_state(100 * MS, timeout=90)
    assert 'going on with the last command' in driver_log(run)
    states = run.history()
    assert max(s['F_e'] for s in states) == 0.02
    assert all(p.alive() for p in run.processes), 'a node died'


def test_pause_step_and_reset_in_lockstep(capsule_sim):
    from std_srvs.srv import SetBool, Trigger
    run = capsule_sim(record=False, lockstep=True)
    ctl = Controller(run)
    ctl.wait_state(0)
    ctl.answer_until(0, 10 * MS, amplitude=0.02, duty_cycle=0.5)
    ctl.answer_until(10 * MS, 20 * MS)                           # an empty answer: no change
    res = run.probe.call(SetBool, '/capsule_simulator/pause', SetBool.Request(data=True))
    assert res.success and 'paused at t = 0.020000000 s' in res.message
    ctl.answer(20 * MS)                                          # answered while paused: time stays
    step = run.probe.call(Trigger, '/capsule_simulator/step')
    assert step.success and step.message == 't = 0.021000000 s'
    run.probe.call(SetBool, '/capsule_simulator/pause', SetBool.Request(data=False))
    ctl.answer_until(30 * MS, 40 * MS)
    assert run.probe.get_parameters('coil_driver', ['amplitude']) == [0.02]
    # a reset: the instants start again at 0 and wait for their answers
    before = len([t for t, _ in ctl.states.snapshot() if t == 0])
    res = run.probe.call(Trigger, '/capsule_simulator/reset')
    assert res.success
    n_old = len(run.history())
    ctl.states.wait_for(lambda items: len([t for t, _ in items if t == 0]) > before, 30, 'control state 0 again')
    ctl.answer_until(0, 10 * MS, amplitude=0.01)
    wait_until(lambda: any(s['t'] >= 0.005 for s in run.history()[n_old:]), 30, 'the new run past 5 ms')
    new = [s for s in run.history()[n_old:] if 0.001 <= s['t'] <= 0.009]
    assert new and {s['F_e'] for s in new} == {0.01}, 'the answer to t = 0 after the reset does not drive it'


def test_a_dead_controller_is_named_and_the_run_waits(capsule_sim):
    run = capsule_sim(record=False, lockstep=True)
    run.probe.set_parameters('coil_driver', {'lockstep_timeout': 0.5})
    climber = run.start_controller('fold_climber')
    s = run.run_until(lambda s: s['t'] >= 0.5, sim_time=5.0)
    assert s['F_e'] in (0.0, 0.015)
    pattern = r'no answer on coil/command to the control instant t = ([\d.]+) s for 0.5 s: waiting \(0 publisher'
    climber.proc.send_signal(signal.SIGKILL)
    climber.proc.wait(10)
    found = wait_until(lambda: (f := re.findall(pattern, driver_log(run))) and
                       len([t for t in f if float(t) >= 0.5]) >= 2 and f, 60, 'the dead controller named twice')
    t_k = float(found[-1])
    assert t_k >= 0.5
    assert max(s['t'] for s in run.history()) <= t_k + 1e-9, 'time went on without the controller'
    assert run.simulator.alive() and run.coil_driver.alive()


# --------------------------------------------------------------------------- the documented example
def example_controller() -> str:
    """The minimal lockstep controller of docs/nodes.md, exactly as printed there."""
    text = (ROOT / 'docs' / 'nodes.md').read_text()
    m = re.search(r'<!-- lockstep-example -->\s*```python\n(.*?)```', text, re.S)
    assert m, 'docs/nodes.md has no lockstep example'
    return m.group(1)


def test_the_documented_lockstep_controller_runs_as_printed(capsule_sim, tmp_path):
    code = example_controller()
    assert len(code.strip().splitlines()) <= 45
    path = tmp_path / 'my_controller.py'
    path.write_text(code)
    run = capsule_sim(lockstep=True, record=False)
    ctl = run.start_controller([sys.executable, str(path)])
    first = run.run_until(lambda s: s['x_c'] > 0.005, sim_time=20.0)
    assert max(s['F_e'] for s in run.history()) == 0.02, 'the example drove it at 20 mN'
    off = run.run_until(lambda s: s['t'] >= first['t'] + 0.2, sim_time=5.0)
    tail = [s['F_e'] for s in run.history() if first['t'] + 0.02 <= s['t'] <= off['t']]
    assert tail and set(tail) == {0.0}, 'the example stops pushing once the capsule is 5 mm on'
    assert ctl.alive()
