"""SerializedTemplate and the CDR readers: bytes and the message built the ordinary way agree."""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_sim.cdr import (CdrReader, JointStateData, JointStateReader, JointTrajectoryData,
                         JointTrajectoryReader, LabelledArrayReader, SerializedTemplate,
                         read_float64, read_joint_state, read_labelled_cdr)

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


def joint_state(names, positions, velocities, efforts, stamp_ns=0, frame_id='') -> JointState:
    message = JointState(name=names, position=positions, velocity=velocities, effort=efforts)
    message.header.frame_id = frame_id
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    return message


# empty sequences where the next field would be misaligned, several joints, UTF-8, nothing
JOINT_STATES = [
    joint_state(['abcde'], [], [1.0], [], 12_000_000_999, 'pam_joint_link'),
    joint_state(['abcde'], [], [], [2.0]),
    joint_state(['a', 'bé', 'c'], [0.1, -0.2, 3e-9], [math.inf, 0.0, -1.0], [math.nan]),
    joint_state(['pam_joint'], [0.25], [-0.5], [1.5], 2**31 * 10**9 - 1, 'x' * 7),
    JointState(),
]


@pytest.mark.parametrize('message', JOINT_STATES, ids=range(len(JOINT_STATES)))
def test_joint_state_reader_returns_the_fields_of_the_message(message) -> None:
    from rclpy.serialization import serialize_message

    data = serialize_message(message)
    fields = read_joint_state(data)
    expected = JointStateData.from_message(message)
    assert (fields.sec, fields.nanosec, fields.name) == (expected.sec, expected.nanosec,
                                                         expected.name)
    for got, want in ((fields.position, expected.position), (fields.velocity, expected.velocity),
                      (fields.effort, expected.effort)):
        np.testing.assert_array_equal(np.array(got, dtype=float), np.array(want, dtype=float))


def test_joint_state_reader_follows_layout_changes() -> None:
    """A reader keeping the last layout returns what the plain reader does, message by message."""
    slots = SerializedTemplate.sentinels(3)
    template = SerializedTemplate(joint_state(['pam_joint'], slots[:1], slots[1:2], slots[2:],
                                              0, 'pam_joint_link'),
                                  {'p': slots[:1], 'v': slots[1:2], 'e': slots[2:]})
    templated = [template.fill(k * 10**7, p=0.1 * k, v=-k, e=k * k) for k in range(3)]
    # as long as the templated ones, with other array lengths or another joint name
    others = [_serialised(message) for message in (
        joint_state(['pam_joint'], [1.0, 2.0], [], [3.0, 4.0], 5, 'pam_joint_link'),
        joint_state(['pam_joint'], [], [1.0, 2.0], [3.0, 4.0], 6, 'pam_joint_link'),
        joint_state(['pam_joinu'], [1.0], [2.0], [3.0], 7, 'pam_joint_link'),
        *JOINT_STATES)]
    assert len(others[0]) == len(others[1]) == len(others[2]) == len(templated[0])
    reader = JointStateReader()
    sequence = templated + others[:3] + templated + others + templated[::-1]
    for data in sequence:
        assert repr(reader(data)) == repr(read_joint_state(data))
    assert reader(templated[2]).position == (0.2,)
    with pytest.raises(ValueError, match='unreadable JointState'):
        reader(templated[0][:-4])


def trajectory(points: int, joints: int = 1, ragged: bool = False, stamp_ns: int = 0):
    """Make a preview-like trajectory; ``ragged``: its last point without velocities."""
    message = preview([0.1 * i for i in range(points)], [0.0] * points, stamp_ns)
    message.joint_names = ['pam_joint', 'elbow', 'wrist'][:joints]
    for point in message.points:
        point.positions = [point.positions[0]] * joints
        point.velocities = [] if ragged and point is message.points[-1] else [0.5] * joints
    return message


def test_joint_trajectory_reader_returns_the_fields_of_the_message() -> None:
    messages = [trajectory(51, stamp_ns=12_340_000_001), trajectory(1), trajectory(3, 2),
                trajectory(4, ragged=True), JointTrajectory(),
                # as long as the first, its points laid out otherwise: velocities as effort
                trajectory(51, stamp_ns=5)]
    for point in messages[-1].points:
        point.velocities, point.effort = [], [0.25]
    assert len(_serialised(messages[0])) == len(_serialised(messages[-1]))
    reader = JointTrajectoryReader()
    for message in messages + messages[::-1] + messages[:1]:
        data = _serialised(message)
        fields = reader(data)
        expected = JointTrajectoryData.from_message(message)
        assert (fields.sec, fields.nanosec, fields.joint_names, fields.offsets) == (
            expected.sec, expected.nanosec, expected.joint_names, expected.offsets)
        assert [tuple(p) for p in fields.positions] == [tuple(p) for p in expected.positions]
    with pytest.raises(ValueError, match='unreadable JointTrajectory'):
        reader(_serialised(messages[0])[:-8])


def test_float64_and_labelled_readers() -> None:
    from rclpy.serialization import serialize_message

    for value in (0.0, -3.5, 1e300, math.inf):
        assert read_float64(serialize_message(Float64(data=value))) == value
    assert math.isnan(read_float64(serialize_message(Float64(data=math.nan))))
    two = Float64MultiArray(layout=MultiArrayLayout(dim=[
        MultiArrayDimension(label='a1,b1', size=2, stride=2),
        MultiArrayDimension(label='second', size=1, stride=1)], data_offset=3),
        data=[0.5, 0.25])
    assert read_labelled_cdr(serialize_message(two)) == ('a1,b1', (0.5, 0.25))
    assert read_labelled_cdr(serialize_message(Float64MultiArray(data=[1.0]))) == (None, (1.0,))
    assert read_labelled_cdr(serialize_message(Float64MultiArray())) == (None, ())


def test_labelled_array_reader_follows_layout_changes() -> None:
    from pam_control.estimator_node import labelled_array

    slots = SerializedTemplate.sentinels(4)
    template = SerializedTemplate(labelled_array(['a1', 'a2', 'b1', 'b2'], slots),
                                  {'data': slots}, stamped=False)
    templated = [template.fill(data=[-2.0 + k, 0.9, 0.01 * k, 0.02]) for k in range(3)]
    others = [_serialised(message) for message in (
        labelled_array(['a1', 'a2', 'b1', 'b3'], [1.0, 2.0, 3.0, 4.0]),     # same length
        labelled_array(['a1', 'b1'], [1.0, 2.0]), Float64MultiArray(data=[1.0]),
        Float64MultiArray())]
    reader = LabelledArrayReader()
    for data in templated + others + templated + others[::-1] + templated:
        assert reader(data) == read_labelled_cdr(data)
    assert reader(templated[1]) == ('a1,a2,b1,b2', (-1.0, 0.9, 0.01, 0.02))
    with pytest.raises(ValueError, match='unreadable Float64MultiArray'):
        reader(templated[0][:-4])


def test_unreadable_bytes_are_refused_other_encodings_read(capfd) -> None:
    from rclpy.serialization import serialize_message

    data = serialize_message(JOINT_STATES[3])
    for broken in (b'', data[:2], data[:30], b'\x00\x01\x00\x00' + b'\xff' * 40):
        with pytest.raises(ValueError, match='unreadable JointState'):
            read_joint_state(broken)
    with pytest.raises(ValueError, match='unreadable Float64'):
        read_float64(b'\x00\x01\x00\x00\x00')
    # big-endian CDR (another machine's DDS): not the fast path, read by rclpy's deserialiser
    assert read_float64(b'\x00\x00\x00\x00' + struct.pack('>d', 2.5)) == 2.5
    # malformed little-endian bytes never reach rclpy's C deserialiser, which prints a line to
    # stderr for every message it refuses (unthrottled: a flood at 100 Hz)
    capfd.readouterr()
    preview = _serialised(trajectory(3))
    readers = JointStateReader(), JointTrajectoryReader(), LabelledArrayReader()
    for read, broken in ((read_joint_state, data[:len(data) - 4]),
                         (readers[0], data[:len(data) - 4]), (readers[1], preview[:-8]),
                         (readers[2], b'\x00\x01\x00\x00\x05\x00\x00\x00')):
        with pytest.raises(ValueError, match='unreadable'):
            read(broken)
    refused = 0
    for message in (data, preview):       # a count or length field set far too large
        for offset in range(12, 64, 4):
            broken = bytearray(message)
            broken[offset:offset + 4] = struct.pack('<I', 100_000)
            read = readers[0] if message is data else readers[1]
            try:
                read(bytes(broken))
            except ValueError:
                refused += 1
    assert refused > 4 and capfd.readouterr().err == ''


def test_unstamped_and_clock_templates() -> None:
    slot = SerializedTemplate.sentinels(1)
    value = SerializedTemplate(Float64(data=slot[0]), {'data': slot}, stamped=False)
    assert deserialize_message(value.fill(data=-1.25), Float64) == Float64(data=-1.25)
    assert deserialize_message(value.fill(data=[4.0]), Float64) == Float64(data=4.0)
    with pytest.raises(ValueError):
        value.fill(data=[1.0, 2.0])          # one slot, two values
    for number, expected in ((np.float64(0.5), 0.5), (np.int64(3), 3.0), (np.array(2.0), 2.0),
                             (np.array([1.5]), 1.5)):
        assert deserialize_message(value.fill(data=number), Float64).data == expected
    clock = SerializedTemplate(Clock(), {})
    expected = Clock()
    expected.clock.sec, expected.clock.nanosec = 12, 345_000_000
    assert deserialize_message(clock.fill(12_345_000_000), Clock) == expected
    assert CdrReader(clock.fill(7)).stamp() == (0, 7)
    assert CdrReader(clock.fill(np.int64(3_000_000_001))).stamp() == (3, 1)
    with pytest.raises(ValueError, match='stamp_ns'):
        clock.fill()


def _templated(kind: str) -> tuple[SerializedTemplate, Any, dict[str, Any], Any]:
    """(template, values to fill, stamp, the same message built the ordinary way) of a kind."""
    slots = SerializedTemplate.sentinels(3)
    stamp = 12_340_000_001
    if kind == 'joint_state':
        template = SerializedTemplate(
            joint_state(['pam_joint'], slots[:1], slots[1:2], slots[2:], 0, 'pam_joint_link'),
            {'position': slots[:1], 'velocity': slots[1:2], 'effort': slots[2:]})
        values = {'position': 0.125, 'velocity': -2.5, 'effort': 3.75}
        ordinary = joint_state(['pam_joint'], [0.125], [-2.5], [3.75], stamp, 'pam_joint_link')
    elif kind == 'pressure':
        message = FluidPressure(fluid_pressure=slots[0], variance=0.0)
        message.header.frame_id = 'pam_joint_link'
        template = SerializedTemplate(message, {'pressure': slots[:1]})
        values = {'pressure': 4.5e5}
        ordinary = FluidPressure(fluid_pressure=4.5e5, variance=0.0)
        ordinary.header.frame_id = 'pam_joint_link'
        ordinary.header.stamp.sec, ordinary.header.stamp.nanosec = divmod(stamp, 10**9)
    elif kind == 'clock':
        template, values, ordinary = SerializedTemplate(Clock(), {}), {}, Clock()
        ordinary.clock.sec, ordinary.clock.nanosec = divmod(stamp, 10**9)
    elif kind == 'float64':
        template = SerializedTemplate.float64()
        values, ordinary, stamp = {'data': 6.5}, Float64(data=6.5), None
    else:
        from pam_control.estimator_node import labelled_array

        names = ['a1', 'a2', 'b1', 'b2', 'c']
        template = SerializedTemplate(labelled_array(names, SerializedTemplate.sentinels(5)),
                                      {'data': SerializedTemplate.sentinels(5)}, stamped=False)
        data = [-1.9, 0.9, 0.01, 0.02, -1e-4]
        values, ordinary, stamp = {'data': data}, labelled_array(names, data), None
    return template, values, stamp, ordinary


KINDS = ('joint_state', 'pressure', 'clock', 'float64', 'labelled')


def test_template_over_dds_equals_ordinary(ros_context, spin_nodes, wait_until) -> None:
    """Over DDS, template bytes and an ordinary publish of the same message arrive alike."""
    import rclpy

    node = rclpy.create_node('template_dds_probe', context=ros_context)
    received: dict[tuple[str, str], bytes] = {}
    sends = []
    for kind in KINDS:
        template, values, stamp, ordinary = _templated(kind)
        for way, payload in (('template', template.fill(stamp, **values)),
                             ('ordinary', ordinary)):
            topic = f'{kind}_{way}'
            node.create_subscription(type(ordinary), topic,
                                     lambda data, key=(kind, way): received.setdefault(key, data),
                                     10, raw=True)
            sends.append((node.create_publisher(type(ordinary), topic, 10), payload))
    spin_nodes(node)

    def publish_until_received() -> bool:
        for publisher, payload in sends:
            publisher.publish(payload)
        return len(received) == 2 * len(KINDS)

    assert wait_until(publish_until_received, timeout=20.0, poll=0.05)
    names = {'joint_state': 'sensor_msgs/msg/JointState', 'clock': 'rosgraph_msgs/msg/Clock',
             'pressure': 'sensor_msgs/msg/FluidPressure', 'float64': 'std_msgs/msg/Float64',
             'labelled': 'std_msgs/msg/Float64MultiArray'}
    for kind in KINDS:
        template_bytes, ordinary_bytes = received[(kind, 'template')], received[(kind, 'ordinary')]
        assert len(template_bytes) == len(ordinary_bytes), kind
        # rosbags' strict reader (the message ends where the bytes end) decodes both alike
        assert repr(TYPESTORE.deserialize_cdr(template_bytes, names[kind])) == repr(
            TYPESTORE.deserialize_cdr(ordinary_bytes, names[kind])), kind
        _, _, _, ordinary = _templated(kind)
        assert deserialize_message(template_bytes, type(ordinary)) == ordinary, kind


def test_loop_nodes_bytes_read_by_a_strict_reader(ros_context, spin_nodes, wait_until) -> None:
    """Over DDS, what joint_sim, estimator and controller publish decodes with rosbags."""
    import rclpy
    from rclpy.parameter import Parameter

    from pam_control.controller_node import MvcControllerNode
    from pam_control.estimator_node import MrlsEstimatorNode
    from pam_sim.joint_sim_node import JointSimNode

    simulator = JointSimNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True)])          # realtime, publishing /clock
    estimator = MrlsEstimatorNode(context=ros_context)
    controller = MvcControllerNode(context=ros_context, parameter_overrides=[
        Parameter('law', value='pid')])
    probe = rclpy.create_node('loop_bytes_probe', context=ros_context)
    topics = {'/clock': Clock, 'joint_states': JointState, 'valve_applied': Float64,
              'arx_params': Float64MultiArray, 'valve_command': Float64,
              'load_torque': Float64, 'muscle_pressure/agonist': FluidPressure}
    received: dict[str, list[bytes]] = {topic: [] for topic in topics}
    for topic, kind in topics.items():
        probe.create_subscription(kind, topic, received[topic].append, 50, raw=True)
    spin_nodes(simulator, estimator, controller, probe)
    assert wait_until(lambda: all(len(r) >= 3 for r in received.values()), timeout=20.0)
    for topic, kind in topics.items():
        name = f'{kind.__module__.split(".")[0]}/msg/{kind.__name__}'
        for data in received[topic][:3]:
            decoded = TYPESTORE.deserialize_cdr(data, name)
            assert repr(decoded) == repr(TYPESTORE.deserialize_cdr(
                _serialised(deserialize_message(data, kind)), name)), topic
    state = TYPESTORE.deserialize_cdr(received['joint_states'][0], 'sensor_msgs/msg/JointState')
    assert list(state.name) == ['pam_joint'] and state.header.frame_id == 'pam_joint_link'
    assert len(state.position) == len(state.velocity) == len(state.effort) == 1
    clock = TYPESTORE.deserialize_cdr(received['/clock'][-1], 'rosgraph_msgs/msg/Clock')
    assert clock.clock.sec * 10**9 + clock.clock.nanosec > 0
    params = TYPESTORE.deserialize_cdr(received['arx_params'][0],
                                       'std_msgs/msg/Float64MultiArray')
    assert params.layout.dim[0].label == 'a1,a2,b1,b2' and len(params.data) == 4
    assert 0.0 <= read_float64(received['valve_command'][0]) <= 10.0


def _serialised(message: Any) -> bytes:
    """Serialise ``message`` as an ordinary publish sends it (the buffer cut to the message)."""
    template = SerializedTemplate(message, {}, stamped=False)
    return bytes(template.data)
