"""SerializedTemplate: the bytes it publishes decode to the message built the ordinary way."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_sim.ros_common import SerializedTemplate

POINTS = 51
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def preview(positions, velocities, stamp_ns: int = 0) -> JointTrajectory:
    message = JointTrajectory(joint_names=['pam_joint'], points=[
        JointTrajectoryPoint(positions=[p], velocities=[v],
                             time_from_start=Duration(sec=i // 100, nanosec=(i % 100) * 10**7))
        for i, (p, v) in enumerate(zip(positions, velocities))])
    message.header.frame_id = 'pam_joint_link'
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    return message


def test_filled_template_equals_the_serialised_message() -> None:
    sentinels = [1e300 * (1 + i / 1024) for i in range(2 * POINTS)]
    template = SerializedTemplate(preview(sentinels[:POINTS], sentinels[POINTS:]),
                                  {'position': sentinels[:POINTS],
                                   'velocity': sentinels[POINTS:]})
    rng = np.random.default_rng(0)
    for stamp_ns in (0, 12_340_000_000, 2**31 * 10**9 - 1):
        positions, velocities = rng.normal(size=POINTS), rng.normal(size=POINTS)
        data = template.fill(stamp_ns, position=positions, velocity=velocities)
        # (not byte-equal: Fast CDR leaves alignment padding uninitialised)
        expected = preview(positions, velocities, stamp_ns)
        assert deserialize_message(data, JointTrajectory) == expected
        # exactly the CDR of the message, as a publisher sends it: rosbags reads it
        assert TYPESTORE.deserialize_cdr(data, 'trajectory_msgs/msg/JointTrajectory').points[
            7].positions[0] == positions[7]


def test_missing_or_repeated_sentinel_is_refused() -> None:
    state = JointState(name=['j'], position=[7.0, 7.0], velocity=[3.0])
    with pytest.raises(ValueError, match='not found exactly once'):
        SerializedTemplate(state, {'position': [5.0]})
    with pytest.raises(ValueError, match='not found exactly once'):
        SerializedTemplate(state, {'position': [7.0]})
    data = SerializedTemplate(state, {'velocity': [3.0]}).fill(5, velocity=[1.5])
    expected = JointState(name=['j'], position=[7.0, 7.0], velocity=[1.5])
    expected.header.stamp.nanosec = 5
    assert deserialize_message(data, JointState) == expected
    assert len(TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState').position) == 2


def test_generator_bytes_read_by_a_strict_reader(ros_context, spin_nodes, wait_until) -> None:
    """Over DDS, the generator's templated reference and preview decode with rosbags' reader."""
    import rclpy
    from rclpy.parameter import Parameter

    from pam_control.trajectory_node import TrajectoryGeneratorNode

    generator = TrajectoryGeneratorNode(context=ros_context, parameter_overrides=[
        Parameter('mode', value='sine')])
    probe = rclpy.create_node('template_probe', context=ros_context)
    received: dict[str, bytes] = {}
    for topic, kind in (('reference', JointState), ('reference_preview', JointTrajectory)):
        probe.create_subscription(kind, topic,
                                  lambda data, topic=topic: received.setdefault(topic, data),
                                  10, raw=True)
    spin_nodes(generator, probe)
    assert wait_until(lambda: len(received) == 2, timeout=20.0)
    # rosbags checks that the message ends where the bytes end, as Fast CDR's C++ readers do
    reference = TYPESTORE.deserialize_cdr(received['reference'], 'sensor_msgs/msg/JointState')
    preview_message = TYPESTORE.deserialize_cdr(received['reference_preview'],
                                                'trajectory_msgs/msg/JointTrajectory')
    assert list(reference.name) == ['pam_joint'] and len(preview_message.points) == 51
    assert all(abs(p.positions[0]) < 1.0 for p in preview_message.points)


def test_template_length_is_what_a_publisher_sends(ros_context, spin_nodes, wait_until) -> None:
    """Over DDS: a template holds exactly the bytes an ordinary publish of its message sends."""
    import rclpy

    messages = {
        'trajectory': JointTrajectory(joint_names=['pam_joint'], points=[
            JointTrajectoryPoint(positions=[0.1 * i], velocities=[0.0],
                                 time_from_start=Duration(nanosec=i * 10_000_000))
            for i in range(POINTS)]),
        'state': JointState(name=['pam_joint'], position=[1.0], velocity=[2.0])}
    node = rclpy.create_node('template_length_probe', context=ros_context)
    received: dict[str, bytes] = {}
    publishers = {}
    for topic, message in messages.items():
        node.create_subscription(type(message), topic,
                                 lambda data, topic=topic: received.setdefault(topic, data),
                                 10, raw=True)
        publishers[topic] = node.create_publisher(type(message), topic, 10)
    spin_nodes(node)

    def publish_until_received() -> bool:
        for topic, message in messages.items():
            publishers[topic].publish(message)
        return len(received) == len(messages)

    assert wait_until(publish_until_received, timeout=20.0, poll=0.05)
    for topic, message in messages.items():
        assert len(SerializedTemplate(message, {}).data) == len(received[topic]), topic
