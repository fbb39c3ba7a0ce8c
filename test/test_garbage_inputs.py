"""
Garbage on every input topic of each node process.

Garbage on every input topic of each node process: no node dies, the valve stays in range, and
the node's counters and throttled warnings say what was dropped.

Garbage: NaN, ±inf and huge values, a wrong joint name, an empty JointState, a JointState
without positions, stamps that go backwards, malformed labelled arrays and previews. Each node
runs as its console script in a process of its own; the test publishes from an observer node.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from process_harness import Observer, ProcessHarness, require_scripts

pytestmark = pytest.mark.ros

BAD_NUMBERS = (math.nan, math.inf, -math.inf, 1e300, -1e300)


def joint_state(position: float, stamp: float, name: str = 'pam_joint') -> Any:
    from sensor_msgs.msg import JointState

    message = JointState(name=[name], position=[position], velocity=[0.0], effort=[0.0])
    message.header.stamp.sec = int(stamp)
    message.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9))
    return message


def bad_joint_states(stamp: float) -> list[tuple[str, Any]]:
    """Make (what, message) pairs, each way a JointState is unusable, stamped from ``stamp``."""
    from sensor_msgs.msg import JointState

    cases: list[tuple[str, Any]] = []
    for i, value in enumerate(BAD_NUMBERS[:3]):
        cases.append((f'position {value}', joint_state(value, stamp + 0.001 * i)))
    cases.append(('wrong joint name', joint_state(0.1, stamp + 0.004, name='elbow')))
    cases.append(('empty JointState', JointState()))
    no_position = joint_state(0.1, stamp + 0.005)
    no_position.position = []
    cases.append(('no position', no_position))
    cases.append(('stamp backwards', joint_state(0.1, stamp - 50.0)))
    return cases


def labelled_array(label: str, data: list[float]) -> Any:
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    message = Float64MultiArray()
    if label is not None:
        message.layout.dim = [MultiArrayDimension(label=label, size=len(data), stride=len(data))]
    message.data = [float(v) for v in data]
    return message


def bad_arx_params() -> list[tuple[str, Any]]:
    return [('NaN coefficient', labelled_array('a1,a2,b1,b2', [math.nan, 0.9, 0.01, 0.01])),
            ('inf coefficient', labelled_array('a1,a2,b1,b2', [-1.9, math.inf, 0.01, 0.01])),
            ('huge coefficient', labelled_array('a1,a2,b1,b2', [-1.9, 0.9, 1e300, -1e300])),
            ('no layout', labelled_array(None, [-1.9, 0.9, 0.01, 0.01])),
            ('labels/size mismatch', labelled_array('a1,a2,b1,b2', [-1.9, 0.9])),
            ('wrong labels', labelled_array('x,y,z', [1.0, 2.0, 3.0])),
            ('empty', labelled_array('', []))]


def bad_previews(stamp: float) -> list[tuple[str, Any]]:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def preview(positions: list[float], name: str = 'pam_joint') -> Any:
        message = JointTrajectory(joint_names=[name])
        message.header.stamp.sec = int(stamp)
        for i, value in enumerate(positions):
            point = JointTrajectoryPoint(positions=[value], velocities=[0.0])
            point.time_from_start.nanosec = i * 10_000_000
            message.points.append(point)
        return message

    return [('empty preview', preview([])), ('NaN preview', preview([math.nan] * 20)),
            ('inf preview', preview([math.inf] * 20)), ('huge preview', preview([1e300] * 20)),
            ('wrong joint preview', preview([0.1] * 20, name='elbow'))]


def publish_all(publisher: Any, cases: list[tuple[str, Any]], pause: float = 0.005) -> None:
    for _, message in cases:
        publisher.publish(message)
        time.sleep(pause)


def finite_arrays(observer: Observer, topic: str) -> bool:
    return all(np.all(np.isfinite(r.message.data)) for r in observer.received(topic))


def still_publishing(observer: Observer, topic: str, after: float, count: int = 5,
                     timeout: float = 30.0) -> bool:
    return observer.wait_for_messages(topic, count, timeout=timeout, since=after)


def wait_matched(observer: Observer, publishers: list[Any], topics: list[str],
                 timeout: float = 20.0) -> bool:
    node = observer.node
    return observer.wait_for(lambda: all(p.get_subscription_count() > 0 for p in publishers)
                             and all(node.count_publishers(t) > 0 for t in topics), timeout)


def run_feed(feed: Callable[[int], None], samples: int) -> None:
    for k in range(samples):
        feed(k)
        time.sleep(0.01)


def feed_until(feed: Callable[[int], None], done: Callable[[], bool],
               timeout: float = 30.0) -> bool:
    """Call ``feed(k)`` every 10 ms until ``done()`` holds or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    k = 0
    while not done():
        if time.monotonic() > deadline:
            return False
        feed(k)
        k += 1
        time.sleep(0.01)
    return True


def test_estimator_survives_garbage(tmp_path: Path) -> None:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    require_scripts('mrls_estimator')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        estimator = harness.start('mrls_estimator')
        observer.subscribe('arx_params', Float64MultiArray)
        observer.subscribe('mrls_diagnostics', Float64MultiArray)
        states = observer.publisher('joint_states', JointState)
        applied = observer.publisher('valve_applied', Float64)
        assert wait_matched(observer, [states, applied], ['/arx_params']), harness.outputs()

        def good(k: int) -> None:
            applied.publish(Float64(data=5.0 + 0.5 * math.sin(0.3 * k)))
            states.publish(joint_state(0.2 * math.sin(0.1 * k), 100.0 + 0.01 * k))

        run_feed(good, 30)
        bad_states = bad_joint_states(100.35)
        publish_all(states, bad_states)
        publish_all(applied, [(str(v), Float64(data=v)) for v in BAD_NUMBERS])
        # A huge but finite angle passes the filter; the estimator must not turn it into NaN.
        states.publish(joint_state(1e300, 100.40))
        after = time.monotonic()
        run_feed(lambda k: good(k + 50), 30)
        assert still_publishing(observer, 'arx_params', after), harness.outputs()
        assert estimator.alive(), harness.outputs()
        assert finite_arrays(observer, 'arx_params')
        diagnostics = dict(zip(
            observer.received('mrls_diagnostics')[-1].message.layout.dim[0].label.split(','),
            observer.received('mrls_diagnostics')[-1].message.data))
    # The 3 non-finite voltages (reliable) and the unusable joint states that arrived (best
    # effort: some may be lost on a loaded machine) are dropped and counted ...
    assert diagnostics['dropped_messages'] >= 3 + 1, diagnostics
    # ... and said so in (throttled) warnings.
    output = estimator.output()
    assert 'dropped joint_states' in output and 'dropped non-finite valve_applied' in output
    assert output.count('dropped joint_states') < len(bad_states), 'warnings not throttled'


def test_joint_sim_survives_garbage_commands(tmp_path: Path) -> None:
    """
    Garbage valve commands to joint_sim are ignored or saturated.

    NaN/±inf commands are ignored, huge and out-of-range ones saturated: valve_applied stays
    finite in [0, 10] V, the simulator keeps publishing, and its warnings name what it did.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    require_scripts('joint_sim')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        simulator = harness.start('joint_sim', params={'mode': 'realtime'})
        observer.subscribe('valve_applied', Float64)
        observer.subscribe('joint_states', JointState)
        commands = observer.publisher('valve_command', Float64)
        assert wait_matched(observer, [commands], ['/joint_states'], timeout=60.0), \
            harness.outputs()
        run_feed(lambda k: commands.publish(Float64(data=6.0)), 20)
        garbage = [*BAD_NUMBERS, -3.0, 12.0]
        for value in garbage:
            commands.publish(Float64(data=value))
            time.sleep(0.02)
        after = time.monotonic()
        assert still_publishing(observer, 'joint_states', after, count=20), harness.outputs()
        assert simulator.alive(), harness.outputs()
        applied = [r.message.data for r in observer.received('valve_applied')]
    assert applied and all(math.isfinite(v) and 0.0 <= v <= 10.0 for v in applied), \
        sorted(set(applied))
    assert 10.0 in applied and 0.0 in applied, 'huge commands were not saturated'
    output = simulator.output()
    assert 'ignored non-finite valve_command' in output
    assert 'saturated' in output
    assert output.count('ignored non-finite valve_command') < 3, 'warnings not throttled'


def test_controller_survives_garbage(tmp_path: Path) -> None:
    """
    Garbage inputs to the controller process never kill it.

    Garbage joint_states, reference, reference_preview and arx_params: the controller keeps
    commanding, every valve_command is finite in [0, 10] V, and the drops are counted
    (controller_diagnostics) and warned.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory

    require_scripts('mvc_controller')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        controller = harness.start('mvc_controller', params={'law': 'pid'})
        observer.subscribe('valve_command', Float64)
        observer.subscribe('controller_diagnostics', Float64MultiArray)
        states = observer.publisher('joint_states', JointState)
        reference = observer.publisher('reference', JointState)
        preview = observer.publisher('reference_preview', JointTrajectory)
        models = observer.publisher('arx_params', Float64MultiArray)
        assert wait_matched(observer, [states, reference, preview, models],
                            ['/valve_command'], timeout=60.0), harness.outputs()

        sent = [0]

        def good(k: int) -> None:
            sent[0] += 1
            stamp = 100.0 + 0.01 * sent[0]
            reference.publish(joint_state(0.1, stamp))
            states.publish(joint_state(0.05 * math.sin(0.1 * k), stamp))

        feed_until(good, lambda: observer.count('valve_command') >= 5)
        base = 100.0 + 0.01 * (sent[0] + 1)
        bad_states = bad_joint_states(base)
        publish_all(states, bad_states)
        publish_all(reference, bad_joint_states(base))
        publish_all(preview, bad_previews(int(base)))
        publish_all(models, bad_arx_params())
        sent[0] += 10
        states.publish(joint_state(1e300, 100.0 + 0.01 * sent[0]))  # finite but absurd
        sent[0] += 1
        after = time.monotonic()
        assert feed_until(good,
                          lambda: observer.count('valve_command', since=after) >= 10), \
            harness.outputs()
        assert controller.alive(), harness.outputs()
        voltages = [r.message.data for r in observer.received('valve_command')]
        last = observer.received('controller_diagnostics')[-1].message
        counters = dict(zip(last.layout.dim[0].label.split(','), last.data))
    assert all(math.isfinite(v) and 0.0 <= v <= 10.0 for v in voltages), sorted(set(voltages))
    # reference and preview are reliable (5 + 7 bad ones); joint_states best effort.
    assert counters['dropped_messages'] >= 10, counters
    assert counters['rejected_models'] >= 5, counters
    output = controller.output()
    for text in ('dropped joint_states', 'dropped reference', 'rejected arx_params'):
        assert text in output, text


def test_trajectory_generator_prbs_answers_garbage_with_nothing(tmp_path: Path) -> None:
    """
    Unusable states get no valve command from the generator, and it says so; it lives on.

    In prbs mode the generator answers each usable joint_states with a PRBS command in range.
    Each unusable one was answered too (~68 extra commands per 50 bad messages in a realtime
    run), and joint_sim applied and the recorder recorded them in the middle of the excitation.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    require_scripts('trajectory_generator')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        generator = harness.start('trajectory_generator', params={'mode': 'prbs'})
        observer.subscribe('valve_command', Float64)
        states = observer.publisher('joint_states', JointState)
        assert wait_matched(observer, [states], ['/valve_command'], timeout=60.0), \
            harness.outputs()
        stamps: list[float] = []

        def feed(k: int, start: float) -> None:
            stamps.append(start + 0.01 * k)
            states.publish(joint_state(0.0, stamps[-1]))

        assert feed_until(lambda k: feed(k, 100.0),
                          lambda: observer.count('valve_command') >= 5), harness.outputs()
        last = stamps[-1]
        garbage = bad_joint_states(last + 1.0) + [
            ('100 s old', joint_state(0.1, last - 100.0)),
            ('first stamp again', joint_state(0.1, stamps[0]))]
        time.sleep(0.2)
        after = time.monotonic()
        for _ in range(5):
            publish_all(states, garbage, pause=0.01)
        time.sleep(1.0)
        assert observer.count('valve_command', since=after) == 0, [
            r.message.data for r in observer.received('valve_command', since=after)]
        assert generator.wait_for_output(r'dropped joint_states \(\d+ so far\)', 5.0), \
            generator.output()
        # and the joint's own samples are answered again
        assert feed_until(lambda k: feed(k, last + 2.0),
                          lambda: observer.count('valve_command', since=after) >= 10), \
            harness.outputs()
        assert generator.alive(), harness.outputs()
        voltages = [r.message.data for r in observer.received('valve_command')]
    assert all(math.isfinite(v) and 4.7 <= v <= 5.3 for v in voltages), sorted(set(voltages))
