"""
Faults across processes.

Faults across processes: the loop as four processes, a killed controller or estimator, and a
recorder stopped by a signal. Every node is its console script, started as a subprocess on a
domain of its own with discovery on localhost (``process_harness``).
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from loop_processes import (COMMAND_TIMEOUT, LOOP_SCRIPTS, START_TIMEOUT, STEP_HEIGHT, Loop,
                            judge_tracking, settled_error, wait_controlling,
                            write_plant_model)
from process_harness import (Observer, ParameterClient, ProcessHarness, read_bag,
                             require_scripts, stamp_seconds)

pytestmark = pytest.mark.ros

SAMPLE_TIME = 0.01  # s

# A stand-in publisher for the recorder test: 100 Hz JointState (unique stamps) and Float64
# (data = sequence number), reliable, as joint_sim publishes them.
TALKER = '''
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('talker')
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
states = node.create_publisher(JointState, 'joint_states', qos)
applied = node.create_publisher(Float64, 'valve_applied', qos)
count = [0]
def tick():
    count[0] += 1
    message = JointState(name=['pam_joint'], position=[1e-3 * count[0]], velocity=[0.0],
                         effort=[0.0])
    message.header.stamp = node.get_clock().now().to_msg()
    states.publish(message)
    applied.publish(Float64(data=float(count[0])))
node.create_timer(0.01, tick)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
'''

IN_FLIGHT_MARGIN = 0.02  # s: messages the observer got this close to the signal may be in flight


@pytest.mark.parametrize('sig, storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')],
                         ids=['SIGINT-mcap', 'SIGTERM-sqlite3'])
def test_recorder_signal_keeps_every_message(sig: int, storage: str, tmp_path: Path) -> None:
    """
    A recorder stopped by a signal leaves a readable, complete bag.

    The recorder stopped by ``sig`` mid-run leaves a readable bag with every message the
    observer received up to the signal (identified by stamp / sequence number, not only counted).
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    require_scripts('bag_recorder')
    bag = tmp_path / 'bag'
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        observer.subscribe('joint_states', JointState)
        observer.subscribe('valve_applied', Float64)
        recorder = harness.start('bag_recorder', params={
            'output': str(bag), 'storage': storage,
            'topics': ['joint_states', 'valve_applied'],
            'types': ['sensor_msgs/msg/JointState', 'std_msgs/msg/Float64']})
        harness.start('python', '-c', TALKER)
        node = observer.node
        assert observer.wait_for(lambda: node.count_subscribers('/joint_states') >= 2
                                 and node.count_subscribers('/valve_applied') >= 2
                                 and observer.count('valve_applied') > 0, timeout=20.0), \
            harness.outputs()
        time.sleep(3.0)
        signalled = time.monotonic()
        recorder.send(sig)
        code = recorder.stop(sig, timeout=15.0)
        assert code == 0, harness.outputs()
        seen_states = observer.received('joint_states')
        seen_applied = observer.received('valve_applied')
    assert recorder.wait_for_output(r'closed: \d+ message', 1.0), recorder.output()
    recorded = read_bag(bag)
    bag_stamps = sorted(stamp_seconds(m) for _, m in recorded['/joint_states'])
    bag_sequence = sorted(int(m.data) for _, m in recorded['/valve_applied'])
    assert bag_sequence == list(range(bag_sequence[0], bag_sequence[-1] + 1)), 'gap in bag'
    # From the first message the recorder matched in time for, up to the signal.
    cutoff = signalled - IN_FLIGHT_MARGIN
    before_states = [stamp_seconds(r.message) for r in seen_states
                     if r.time < cutoff and stamp_seconds(r.message) >= bag_stamps[0]]
    before_applied = [int(r.message.data) for r in seen_applied
                      if r.time < cutoff and int(r.message.data) >= bag_sequence[0]]
    assert len(before_applied) > 50, 'the recorder matched too late to judge'
    # Every message the observer saw before the signal is in the bag ...
    assert not set(before_states) - set(bag_stamps)
    assert not set(before_applied) - set(bag_sequence)
    # ... so up to the last stamp before the signal the bag has at least as many.
    last = max(before_states)
    assert sum(s <= last for s in bag_stamps) >= sum(s <= last for s in before_states)
    in_flight = [int(r.message.data) for r in seen_applied
                 if cutoff <= r.time < signalled and int(r.message.data) not in bag_sequence]
    print(f'{signal.Signals(sig).name}/{storage}: bag {len(bag_sequence)} valve_applied, '
          f'{len(bag_stamps)} joint_states; observer before signal {len(before_applied)}; '
          f'in flight and not recorded: {len(in_flight)}')


def test_a_recorder_without_cpu_for_seconds_loses_nothing(tmp_path: Path) -> None:
    """
    A recorder process stopped (SIGSTOP) for 3 s while joint_sim publishes at 100 Hz.

    Its process gets no CPU at all (swap, an overloaded computer, a debugger), so its DDS
    readers acknowledge nothing; joint_sim's publishers keep their last 1000 samples for it
    (``PUBLISHER_QOS``), and once it runs again it asks for them: the bag has every sample
    from the first it matched to the last, in order. (The repair needs the publisher: one that
    ends within a second or two of the resumption, before Fast DDS's next heartbeat, takes the
    rest with it.)
    """
    require_scripts('bag_recorder', 'joint_sim')
    bag = tmp_path / 'bag'
    with ProcessHarness(tmp_path) as harness:
        recorder = harness.start('bag_recorder', params={
            'output': str(bag), 'topics': ['joint_states', 'valve_applied'],
            'types': ['sensor_msgs/msg/JointState', 'std_msgs/msg/Float64']})
        assert recorder.wait_for_output(r'recording \d+ topic', START_TIMEOUT), \
            harness.outputs()
        # stamps on simulated time (k Ts) name each sample; the stop comes once the recorder
        # has matched joint_sim (its topics found: 0.1 s on a quiet machine, over 2 s under
        # load) and a second of samples, and at least 4 s go on after it, so the publishers
        # are there to repair the gap
        simulator = harness.start('joint_sim', params={'mode': 'realtime', 'duration': 12.0,
                                                       'use_sim_time': True})
        assert simulator.wait_for_output(r'realtime', START_TIMEOUT), harness.outputs()
        started = time.monotonic()
        assert recorder.wait_for_output(r'recording /ground_truth/joint_states', START_TIMEOUT), \
            harness.outputs()
        time.sleep(1.0)
        recorder.send(signal.SIGSTOP)
        stop_sample = (time.monotonic() - started) / SAMPLE_TIME   # realtime: k Ts ≈ wall
        time.sleep(3.0)
        recorder.send(signal.SIGCONT)
        assert simulator.popen.wait(timeout=30.0) == 0, harness.outputs()
        time.sleep(1.0)
        assert recorder.stop(signal.SIGINT, timeout=15.0) == 0, harness.outputs()
    steps = int(simulator.wait_for_output(r'steps=(\d+)', 1.0).group(1))
    recorded = read_bag(bag)
    for topic in ('/joint_states', '/ground_truth/joint_states'):
        index = np.round(np.array([stamp_seconds(m) for _, m in recorded[topic]]) / SAMPLE_TIME)
        assert index[0] < stop_sample - 50 and index[-1] == steps, \
            (topic, index[0], stop_sample, index[-1], steps)
        missing = sorted(set(range(int(index[0]), steps + 1)) - set(index.astype(int)))
        assert not missing and np.all(np.diff(index) == 1), (topic, missing[:10], len(missing))
    print(f'recorder stopped 3 s of {steps} steps: ' +
          ', '.join(f'{t} {len(m)}' for t, m in recorded.items()))


# -- the loop as four processes ----------------------------------------------------------------

DELIVERY_MARGIN = 0.05  # s: the last command's period, the watchdog's tick and one state
# s of wall time for the 5 V to show after a SIGKILL: a process killed while it held the lock
# of one of its Fast DDS shared-memory ports stalls every publish to that port for Fast DDS's
# lock timeout (about 1 s each; joint_sim silent 1.0-3.2 s, in 4 of 20 kills of this test under
# load; its stack in boost::interprocess_mutex::lock under SharedMemManager::Port::try_push,
# bench/bench_kill_stall.py). Simulated time stalls with it, so the watchdog still trips 0.2 s
# of simulated time after the last command.
KILL_STALL_TIMEOUT = 15.0


def start_loop(tmp_path: Path, harness: ProcessHarness, observer: Observer) -> tuple[Loop, float]:
    """
    Start the closed loop.

    Start simulator, estimator and controller, wait until the controller commands, and
    return the loop and the simulated time then.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    model_file = tmp_path / 'model.yaml'
    write_plant_model(model_file)
    for topic, kind in (('joint_states', JointState), ('reference', JointState),
                        ('valve_applied', Float64), ('valve_command', Float64),
                        ('arx_params', Float64MultiArray),
                        ('controller_diagnostics', Float64MultiArray)):
        observer.subscribe(topic, kind)
    loop = Loop(harness, observer, model_file, {})
    loop.start('joint_sim', mode='realtime', command_timeout=COMMAND_TIMEOUT)
    loop.start('mrls_estimator')
    loop.start('mvc_controller')
    # joint_states too: the steps are scheduled from the observer's simulated time.
    assert observer.wait_for(lambda: observer.count('valve_command') > 20
                             and observer.count('arx_params') > 20
                             and observer.count('joint_states') > 0, timeout=START_TIMEOUT), \
        f'observer got {observer.counts()}\n' + harness.outputs()
    return loop, loop.sim_time()


STEP_LEAD = 1.0  # s of simulated time from setting a step until it happens


def start_ladder(loop: Loop) -> ParameterClient:
    """
    Start the trajectory generator, its steps set at run time.

    Start the generator with its steps far ahead (the reference holds 0 rad meanwhile);
    the steps are then set at run time, so a slow process start cannot eat into them.
    """
    started = time.monotonic()
    loop.start('trajectory_generator', mode='ladder', ladder_step_times=[1e5],
               ladder_step_height=STEP_HEIGHT, preview_decimation=10)
    assert loop.observer.wait_for(lambda: loop.observer.count('reference') > 0,
                                  START_TIMEOUT), loop.harness.outputs()
    wait_controlling(loop, started)
    return ParameterClient(loop.observer, 'trajectory_generator')


def schedule_steps(loop: Loop, client: ParameterClient, steps: list[float],
                   *offsets: float) -> list[float]:
    """Add steps at ``now + STEP_LEAD + offset`` (simulated time) to the ladder."""
    now = loop.sim_time()
    steps = [t for t in steps if t < 1e5] + [round(now + STEP_LEAD + o, 2) for o in offsets]
    successful, reason = client.set('ladder_step_times', steps)
    assert successful, reason
    return steps


def _after_kill(observer: Observer, killed_at: float) -> str:
    """Say what the observer received since the kill (for the failure message)."""
    lines = [f'since the kill: {observer.count(topic, killed_at)} {topic}'
             for topic in ('joint_states', 'valve_applied', 'valve_command')]
    applied = [r.message.data for r in observer.received('valve_applied', since=killed_at)]
    return '\n'.join(lines + [f'last valve_applied: {applied[-5:]}', ''])


def test_four_processes_track_and_survive_controller_kill(tmp_path: Path) -> None:
    """
    A killed controller over four processes.

    Ladder over four processes (realtime, 100 Hz): settled error bounded after every step.
    The controller is SIGKILLed: joint_sim applies 5 V within command_timeout of simulated time
    (the wall time may be seconds more, see KILL_STALL_TIMEOUT); the controller is
    started again and controls from the model file until the estimator's current parameters
    reach it (discovery of its peers took up to seconds: holding 5 V meanwhile let the joint
    drift off, once 32 deg), and the loop tracks the next step.
    """
    require_scripts(*LOOP_SCRIPTS)
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        loop, _ = start_loop(tmp_path, harness, observer)
        generator = start_ladder(loop)
        steps = schedule_steps(loop, generator, [], 0.0, 1.5, 3.0)   # 0 -> 10 -> 20 -> 30 deg
        loop.wait_sim_time(steps[2] + 2.0)
        errors = [settled_error(loop, steps, i, end) for i, end in
                  ((0, steps[1]), (1, steps[2]), (2, steps[2] + 2.0))]

        killed_sim, killed_at = loop.sim_time(), time.monotonic()
        loop.processes['mvc_controller'].stop(signal.SIGKILL)
        centring = observer.wait_for(
            lambda: any(r.message.data == 5.0
                        for r in observer.received('valve_applied', since=killed_at)),
            COMMAND_TIMEOUT + KILL_STALL_TIMEOUT)
        assert centring, _after_kill(observer, killed_at) + harness.outputs()
        centred = next(r.time for r in observer.received('valve_applied', since=killed_at)
                       if r.message.data == 5.0)
        # Simulated time of the first state after 5 V was applied (the watchdog runs on it).
        assert observer.wait_for(lambda: observer.count('joint_states', since=centred) > 0, 5.0)
        centred_sim = stamp_seconds(observer.received('joint_states', since=centred)[0].message)
        time.sleep(0.5)
        restarted_at = time.monotonic()
        held = [r.message.data for r in observer.received('valve_applied', since=centred)
                if r.time < restarted_at]
        assert set(held) == {5.0}, f'valve left 5 V while no controller ran: {set(held)}'
        assert 'valve to 5.0 V' in loop.processes['joint_sim'].output()

        loop.start('mvc_controller')
        assert observer.wait_for(
            lambda: observer.count('valve_command', since=restarted_at) > 20, START_TIMEOUT), \
            harness.outputs()
        control = wait_controlling(loop, restarted_at)
        steps = schedule_steps(loop, generator, steps, 0.0)           # 30 -> 40 deg
        loop.wait_sim_time(steps[3] + 2.0)
        after_restart = settled_error(loop, steps, 3, steps[3] + 2.0)
        for name, process in loop.processes.items():
            assert process.alive(), f'{name} died\n' + harness.outputs()
        missed = loop.missed_fraction()
    print(f'5 V applied {centred_sim - killed_sim:.3f} s simulated ({centred - killed_at:.3f} s '
          f'wall) after SIGKILL; the restarted controller controlled {control["delay"]:.2f} s '
          f'after its start, on ' + ('the model file' if control['model_age'] < 0.0
                                     else 'arx_params'))
    assert centred_sim - killed_sim <= COMMAND_TIMEOUT + DELIVERY_MARGIN
    judge_tracking(missed, {'step 1': errors[0], 'step 2': errors[1], 'step 3': errors[2],
                            'after restart': after_restart})


def arx_vector(received: list) -> np.ndarray:
    return np.array(received[-1].message.data)


def test_estimator_kill_keeps_last_model_and_reconverges(tmp_path: Path) -> None:
    """
    A killed estimator over four processes.

    The estimator is SIGKILLed mid-run: the controller keeps its last model and says so, and
    tracks a step meanwhile; the estimator is started again and its estimates (finite) return
    close to the values before the kill, and the loop tracks the next step.
    """
    from std_msgs.msg import Float64MultiArray

    require_scripts(*LOOP_SCRIPTS)
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        observer.subscribe('mrls_diagnostics', Float64MultiArray)
        loop, _ = start_loop(tmp_path, harness, observer)
        generator = start_ladder(loop)
        steps = schedule_steps(loop, generator, [], 0.0, 1.5)         # 0 -> 10 -> 20 deg
        loop.wait_sim_time(steps[1] + 1.5)
        before = arx_vector(observer.received('arx_params'))
        controller = loop.processes['mvc_controller']
        loop.processes['mrls_estimator'].stop(signal.SIGKILL)
        assert controller.wait_for_output(r'keeping the last model', KILL_STALL_TIMEOUT), \
            harness.outputs()
        steps = schedule_steps(loop, generator, steps, 0.0)           # 20 -> 30 deg, no estimator
        loop.wait_sim_time(steps[2] + 2.0)
        without_estimator = settled_error(loop, steps, 2, steps[2] + 2.0)

        restarted_at = time.monotonic()
        loop.start('mrls_estimator')
        assert observer.wait_for(lambda: observer.count('arx_params', since=restarted_at) > 50,
                                 START_TIMEOUT), harness.outputs()
        assert controller.wait_for_output(r'arx_params arrive again', 5.0), harness.outputs()
        steps = schedule_steps(loop, generator, steps, 0.0)           # 30 -> 40 deg
        loop.wait_sim_time(steps[3] + 2.0)
        after_restart = settled_error(loop, steps, 3, steps[3] + 2.0)
        estimates = np.array([r.message.data
                              for r in observer.received('arx_params', since=restarted_at)])
        diagnostics = observer.received('mrls_diagnostics', since=restarted_at)[-1].message
        updates = dict(zip(diagnostics.layout.dim[0].label.split(','), diagnostics.data))
        for name, process in loop.processes.items():
            assert process.alive(), f'{name} died\n' + harness.outputs()
        missed = loop.missed_fraction()
    after = estimates[-1]
    print(f'arx_params before the kill {np.round(before, 5)}, at the end {np.round(after, 5)}; '
          f'updates since restart {updates["updates"]:.0f}')
    assert np.all(np.isfinite(estimates))
    assert updates['updates'] > 0, 'the restarted estimator never updated'
    judge_tracking(missed, {'without estimator': without_estimator,
                            'after restart': after_restart})
    np.testing.assert_allclose(after, before, rtol=0.5, atol=0.05)
