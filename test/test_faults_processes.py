"""Faults across processes: the loop as four processes, a killed controller or estimator, and a
recorder stopped by a signal. Every node is its console script, started as a subprocess on a
domain of its own with discovery on localhost (``process_harness``).
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from process_harness import Observer, ProcessHarness, read_bag, require_scripts, stamp_seconds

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
    """The recorder stopped by ``sig`` mid-run leaves a readable bag with every message the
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
        time.sleep(1.5)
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
    assert len(before_applied) > 100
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
