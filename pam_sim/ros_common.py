"""
Conventions every pam_manipulator node shares: environment, topic names, QoS, parameters.

This is the only ROS-facing helper module; the algorithms never import it.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import inspect
import operator
import os
import struct
import sys
import tempfile
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from pam_sim.parameters import check_value

__all__ = ['prepare_ros_environment', 'SENSOR_QOS', 'RELIABLE_QOS', 'declare_config',
           'refuse_invalid', 'run_node', 'spin_events', 'Topics', 'SerializedTemplate',
           'CdrReader', 'read_message', 'read_float64', 'read_joint_state', 'read_labelled_cdr',
           'JointStateData', 'JointStateReader', 'JointTrajectoryData', 'JointTrajectoryReader',
           'deserialized', 'LabelledArrayReader']


class Topics:
    """Relative topic names (``--ros-args -r __ns:=/pam`` moves them all)."""

    JOINT_STATES = 'joint_states'
    VALVE_COMMAND = 'valve_command'
    VALVE_APPLIED = 'valve_applied'
    PRESSURE_AGONIST = 'muscle_pressure/agonist'
    PRESSURE_ANTAGONIST = 'muscle_pressure/antagonist'
    LOAD_TORQUE = 'load_torque'
    REFERENCE = 'reference'
    REFERENCE_PREVIEW = 'reference_preview'
    ARX_PARAMS = 'arx_params'
    ESTIMATOR_DIAGNOSTICS = 'mrls_diagnostics'
    CONTROLLER_DIAGNOSTICS = 'controller_diagnostics'
    CLOCK = '/clock'


# REP-2003: sensor streams best effort on the subscriber side; commands and models reliable.
SENSOR_QOS = qos_profile_sensor_data
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST)


def prepare_ros_environment(isolate_domain: bool = False) -> None:
    """
    Set the environment a pam_manipulator process needs before ``rclpy.init``.

    * ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the caller chose a range (a lab
      running the joint across machines sets ``SUBNET`` explicitly).
    * ``ROS_LOG_DIR`` in a temporary folder when neither it nor ``HOME`` is set.
    * With ``isolate_domain`` (the demo and experiment runners, which host every node in one
      process), a ``ROS_DOMAIN_ID`` of their own unless one is set.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_LOG_DIR' not in os.environ and 'HOME' not in os.environ:
        os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='pam_roslog_')
    if isolate_domain and 'ROS_DOMAIN_ID' not in os.environ:
        os.environ['ROS_DOMAIN_ID'] = str(10 + os.getpid() % 90)


def _descriptor(name: str, value: Any, meta: dict[str, Any]) -> ParameterDescriptor:
    unit = meta.get('unit', '')
    text = meta.get('description', '') + (f' [{unit}]' if unit else '')
    if meta.get('choices'):
        text += f' (one of: {", ".join(meta["choices"])})'
    descriptor = ParameterDescriptor(name=name, description=text)
    low, high = meta.get('minimum'), meta.get('maximum')
    if isinstance(value, bool) or low is None or high is None:
        return descriptor
    if isinstance(value, int):
        descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
    elif isinstance(value, float) and not meta.get('exclusive_minimum'):
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return descriptor


def declare_config(node: Node, config: Any, prefix: str = '') -> Any:
    """
    Declare every spec'd field of dataclass ``config`` as a parameter; return the config read.

    Values come from ``--params-file`` / ``-p`` overrides, defaults from ``config``. Out-of-range
    values are refused (the exception names the parameter and the reason), here and later in
    ``set_parameters`` through :func:`refuse_invalid`.
    """
    values = {}
    for config_field in dataclasses.fields(config):
        meta = dict(config_field.metadata)
        if 'description' not in meta:
            continue
        name = prefix + config_field.name
        default = getattr(config, config_field.name)
        if isinstance(default, tuple):
            default = list(default)
        declared = node.declare_parameter(name, default, _descriptor(name, default, meta))
        value = declared.value
        reason = check_value(name, value, meta)
        if reason:
            raise ValueError(f'parameter {reason}')
        values[config_field.name] = tuple(value) if isinstance(
            getattr(config, config_field.name), tuple) else value
    return dataclasses.replace(config, **values)


def refuse_invalid(config_type: type, prefix: str = ''):
    """Make an on-set-parameters callback refusing values outside the specs of ``config_type``."""
    metas = {prefix + f.name: dict(f.metadata) for f in dataclasses.fields(config_type)
             if 'description' in f.metadata}

    def callback(parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            meta = metas.get(parameter.name)
            if meta is None:
                continue
            reason = check_value(parameter.name, parameter.value, meta)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    return callback


#: Seconds between shutdown checks while a node spins (``spin_events``).
SHUTDOWN_POLL = 0.2


class _ShutdownSafeExecutor(SingleThreadedExecutor):
    """
    rclpy's ``SingleThreadedExecutor``, safe to build while a signal shuts the context down.

    rclpy 7.1's ``Executor.__init__`` fails (RCLError) once the context is shut down, before
    it sets ``_sigint_gc``, and ``Executor.__del__`` then prints an AttributeError traceback
    on stderr; this default makes ``__del__`` find nothing to destroy.
    """

    _sigint_gc = None


def spin_single_threaded(node: Node) -> None:
    """``rclpy.spin(node)``: the ``SingleThreadedExecutor`` until the context shuts down."""
    executor = _ShutdownSafeExecutor(context=node.context)
    try:
        executor.add_node(node)
        while node.context.ok():
            executor.spin_once()
    finally:
        executor.shutdown()


def spin_events(node: Node, until: Future | None = None) -> None:
    """
    Spin ``node`` on rclpy's ``EventsExecutor`` until shutdown (or ``until`` completes).

    The events executor costs a fraction of what ``rclpy.spin``'s ``SingleThreadedExecutor``
    does per callback (bench/bench_cross_process.py at 100 Hz: each node process's CPU roughly
    halved). Its ``spin()`` does not return on SIGINT, so it spins in slices of
    :data:`SHUTDOWN_POLL`, between which the signal handlers of ``rclpy.init`` shut the context
    down.
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    until = until if until is not None else Future()
    try:
        while node.context.ok() and not until.done():
            executor.spin_until_future_complete(until, timeout_sec=SHUTDOWN_POLL)
    finally:
        executor.shutdown()


@functools.lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _cdr_length(data: bytes, message_type: type) -> int:
    """Bytes of the CDR message at the start of ``data`` (4 of encapsulation + the payload)."""
    package = message_type.__module__.split('.')[0]
    store = _typestore()
    definition = store.get_msgdef(f'{package}/msg/{message_type.__name__}')
    _, end = definition.deserialize_cdr_le(data[4:], 0, definition.cls, store)
    return 4 + end


#: Encapsulation header of little-endian plain CDR, what Fast DDS sends on this machine.
CDR_LE = b'\x00\x01'
_DOUBLE = struct.Struct('<d')
_UINT32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


class SerializedTemplate:
    """
    A message serialised once; its stamp and chosen float64 values rewritten in place.

    rclpy converts a message from Python to C on every ``publish``: for a ``JointTrajectory``
    of 51 points that is ~145 µs, while publishing the same CDR bytes costs ~3 µs (~3 µs saved
    on a ``JointState``, ~2 µs on a ``Float64``). Build the message with a distinct *sentinel*
    value (:meth:`sentinels`) in every float64 slot to be rewritten; each slot is found by its
    sentinel's bytes in the serialised template. :meth:`fill` writes new values (and the
    stamp) and returns the bytes ``Publisher.publish`` takes; a subscriber decodes exactly the
    message an ordinary publish of the same values sends.

    Parameters
    ----------
    message
        The template. With ``stamped``, its first field is a ``std_msgs/Header`` or a
        ``builtin_interfaces/Time`` (``rosgraph_msgs/Clock``): the stamp is the payload's
        first 8 bytes.
    slots : mapping of str to sequence of float
        Name of a group of slots → the sentinels placed in the message for it, in the order
        :meth:`fill` takes the values.
    stamped : bool
        Whether :meth:`fill` writes a stamp (False for messages without one, ``Float64``).

    Raises
    ------
    ValueError
        A sentinel not found exactly once, or bytes not little-endian CDR.

    """

    def __init__(self, message: Any, slots: dict[str, Sequence[float]],
                 stamped: bool = True) -> None:
        from rclpy.serialization import serialize_message

        data = serialize_message(message)
        # serialize_message returns a buffer longer than the message (88 of 92 bytes for a
        # JointState, 2492 of 2900 for a 51-point trajectory) and readers refuse the extra
        # bytes: keep what rosbags' reader of the type consumes, what a publisher sends.
        self.data = bytearray(data[:_cdr_length(data, type(message))])
        # encapsulation header: 0x00 0x01 = CDR little endian; payload (and alignment) from 4
        if self.data[:2] != CDR_LE:
            raise ValueError('serialised message is not little-endian CDR')
        self.stamped = stamped
        self._doubles = np.frombuffer(self.data, dtype='<f8', offset=4,
                                      count=(len(self.data) - 4) // 8)
        raw = bytes(self.data)
        self._index: dict[str, np.ndarray] = {}
        self._single: dict[str, int] = {}      # groups of one slot: its byte offset
        for name, sentinels in slots.items():
            offsets = []
            for value in sentinels:
                pattern = _DOUBLE.pack(value)
                offset = raw.find(pattern)
                if offset < 0 or raw.find(pattern, offset + 1) >= 0 or (offset - 4) % 8:
                    raise ValueError(f'{name}: sentinel {value!r} not found exactly once')
                offsets.append(offset)
            if len(offsets) == 1:
                self._single[name] = offsets[0]
            else:
                self._index[name] = (np.array(offsets, dtype=int) - 4) // 8

    @staticmethod
    def sentinels(count: int, group: int = 0) -> list[float]:
        """``count`` distinct doubles no signal takes (~1e300), group ``group`` of a template."""
        return [1e300 * (1.0 + (group * 4096 + i) / 65536.0) for i in range(count)]

    def fill(self, stamp_ns: int | None = None, **values: Any) -> bytes:
        """
        Write the stamp [ns] and each group's values; return the bytes to publish.

        A group takes a sequence of its length; a group of one slot also takes a float.
        """
        if self.stamped:
            _STAMP.pack_into(self.data, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        for name, group in values.items():
            offset = self._single.get(name)
            if offset is None:
                self._doubles[self._index[name]] = group
            else:
                if not isinstance(group, (float, int)):
                    (group,) = group
                _DOUBLE.pack_into(self.data, offset, group)
        return bytes(self.data)


class CdrReader:
    """
    Reads a little-endian CDR message field by field (what rclpy's C conversion would build).

    A ``raw=True`` subscription hands the callback the bytes; reading the few fields a node
    needs costs a fraction of the Python message rclpy builds otherwise (~10 µs for a
    ``JointState``). Alignment counts from the payload, after the 4 encapsulation bytes; an
    empty sequence has no alignment padding (as Fast CDR writes it).

    Raises
    ------
    ValueError
        Not little-endian plain CDR (call :func:`read_message` for any encoding).
    struct.error, UnicodeDecodeError
        Bytes that end early or a string that is not UTF-8.

    """

    __slots__ = ('data', 'offset')

    def __init__(self, data: bytes) -> None:
        if data[:2] != CDR_LE:
            raise ValueError('not little-endian CDR')
        self.data = data
        self.offset = 4

    # Alignment counts from the payload at byte 4: to 4 bytes ``(o + 3) & ~3`` as from 0,
    # to 8 bytes ``o + ((4 - o) & 7)``.

    def stamp(self) -> tuple[int, int]:
        """Return a ``builtin_interfaces/Time``: ``(sec, nanosec)``."""
        offset = (self.offset + 3) & ~3
        self.offset = offset + 8
        return _STAMP.unpack_from(self.data, offset)

    def uint32(self) -> int:
        """Return a uint32."""
        offset = (self.offset + 3) & ~3
        self.offset = offset + 4
        return _UINT32.unpack_from(self.data, offset)[0]

    def float64(self) -> float:
        """Return a float64."""
        offset = self.offset + ((4 - self.offset) & 7)
        self.offset = offset + 8
        return _DOUBLE.unpack_from(self.data, offset)[0]

    def string(self) -> str:
        """Read a string, whose length counts the terminating NUL."""
        length = self.uint32()
        start = self.offset
        self.offset = start + length
        if self.offset > len(self.data):
            raise struct.error('string beyond the end of the message')
        return self.data[start:start + length - 1].decode() if length else ''

    def strings(self) -> list[str]:
        """Return a sequence of strings."""
        return [self.string() for _ in range(self.uint32())]

    def float64s(self) -> tuple[float, ...]:
        """Return a sequence of float64."""
        count = self.uint32()
        if not count:
            return ()
        offset = self.offset + ((4 - self.offset) & 7)
        self.offset = offset + 8 * count
        return _doubles(count).unpack_from(self.data, offset)


@functools.lru_cache(maxsize=64)
def _doubles(count: int) -> struct.Struct:
    return struct.Struct(f'<{count}d')


def read_message(data: bytes, message_type: type, fast: Callable[[CdrReader], Any],
                 convert: Callable[[Any], Any]) -> Any:
    """
    Read the serialised ``message_type`` in ``data`` with ``fast``, else rclpy's deserialiser.

    ``fast`` reads little-endian CDR with a :class:`CdrReader`; bytes it cannot read (another
    encoding, or malformed) go to ``rclpy.serialization.deserialize_message`` and ``convert``
    turns that message into what ``fast`` returns. ValueError when neither can read them.
    """
    try:
        return fast(CdrReader(data))
    except (ValueError, struct.error, UnicodeDecodeError):
        return convert(deserialized(data, message_type))


def deserialized(data: bytes, message_type: type) -> Any:
    """Return rclpy's ``message_type`` message of ``data``; ValueError if it cannot read them."""
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(data, message_type)
    except Exception as error:  # noqa: BLE001 - rclpy raises RMWError, TypeError, ...
        raise ValueError(f'unreadable {message_type.__name__} ({len(data)} bytes): '
                         f'{error}') from None


def read_float64(data: bytes) -> float:
    """Return the value of a serialised ``std_msgs/Float64`` (ValueError if unreadable)."""
    if len(data) >= 12 and data[:2] == CDR_LE:
        return _DOUBLE.unpack_from(data, 4)[0]
    return read_message(data, Float64, CdrReader.float64, lambda message: message.data)


class JointStateData(NamedTuple):
    """The fields of a ``sensor_msgs/JointState`` the nodes read (stamp as in its header)."""

    sec: int
    nanosec: int
    name: tuple[str, ...]
    position: Sequence[float]
    velocity: Sequence[float]
    effort: Sequence[float]

    @classmethod
    def from_message(cls, message: JointState) -> JointStateData:
        """Take the fields of a ``JointState`` message."""
        stamp = message.header.stamp
        return cls(stamp.sec, stamp.nanosec, tuple(message.name), message.position,
                   message.velocity, message.effort)


def _joint_state_fields(reader: CdrReader) -> JointStateData:
    sec, nanosec = reader.stamp()
    reader.string()                     # frame_id
    return JointStateData(sec, nanosec, tuple(reader.strings()), reader.float64s(),
                          reader.float64s(), reader.float64s())


def read_joint_state(data: bytes) -> JointStateData:
    """Return the fields of a serialised ``sensor_msgs/JointState`` (ValueError if unreadable)."""
    return read_message(data, JointState, _joint_state_fields, JointStateData.from_message)


@functools.lru_cache(maxsize=32)
def _arrays_struct(start: int, counts: tuple[int, ...]) -> struct.Struct:
    """Unpack the float64 sequences of ``counts`` serialised from byte ``start``, counts first."""
    layout, offset = '<', start
    for count in counts:
        pad = -offset & 3
        layout += f'{pad}xI'
        offset += pad + 4
        if count:
            pad = (4 - offset) & 7
            layout += f'{pad}x{count}d'
            offset += pad + 8 * count
    return struct.Struct(layout)


class JointStateReader:
    """
    Reads serialised ``sensor_msgs/JointState`` messages as :func:`read_joint_state` does.

    One publisher sends the same frame id, names and array lengths every time: when the bytes
    from the stamp to the arrays equal those of the previous message, a single unpack prepared
    for that layout reads the arrays (their lengths checked), ~1 µs instead of ~3 µs. Keep one
    reader per subscription.
    """

    def __init__(self) -> None:
        self._length = -1                  # bytes of the message whose layout is kept
        self._head = b''                   # its bytes 12.. (frame id, names) up to the arrays
        self._names: tuple[str, ...] = ()
        self._arrays: struct.Struct | None = None
        self._counts: tuple[int, int, int] = (0, 0, 0)

    def __call__(self, data: bytes) -> JointStateData:
        """Return the fields of ``data`` (ValueError if unreadable)."""
        if len(data) == self._length and data.startswith(self._head, 12) and \
                data[:2] == CDR_LE:
            values = self._arrays.unpack_from(data, 12 + len(self._head))
            positions, velocities, _ = self._counts
            velocity_at = positions + 1
            effort_at = velocity_at + velocities + 1
            if (values[0], values[velocity_at], values[effort_at]) == self._counts:
                sec, nanosec = _STAMP.unpack_from(data, 4)
                return JointStateData(sec, nanosec, self._names, values[1:velocity_at],
                                      values[velocity_at + 1:effort_at], values[effort_at + 1:])
        return self._read_anew(data)

    def _read_anew(self, data: bytes) -> JointStateData:
        self._length = -1
        try:
            reader = CdrReader(data)
            sec, nanosec = reader.stamp()
            reader.string()                # frame_id
            names = tuple(reader.strings())
            start = reader.offset
            arrays = reader.float64s(), reader.float64s(), reader.float64s()
        except (ValueError, struct.error, UnicodeDecodeError):
            return read_joint_state(data)  # rclpy's deserialiser reads it, or ValueError
        if reader.offset == len(data):     # exactly one message: keep its layout
            counts = tuple(len(array) for array in arrays)
            self._length, self._head, self._names = len(data), data[12:start], names
            self._arrays, self._counts = _arrays_struct(start, counts), counts
        return JointStateData(sec, nanosec, names, *arrays)


def _items(indices: list[int]) -> Callable[[Sequence[Any]], tuple]:
    """``operator.itemgetter`` of ``indices`` that returns a tuple for a single index too."""
    if len(indices) == 1:
        (index,) = indices
        return lambda values: (values[index],)
    return operator.itemgetter(*indices)


class JointTrajectoryData(NamedTuple):
    """The fields of a ``trajectory_msgs/JointTrajectory`` a preview reader needs."""

    sec: int
    nanosec: int
    joint_names: tuple[str, ...]
    positions: list[Sequence[float]]      # of each point
    offsets: list[tuple[int, int]]        # time_from_start of each point: (sec, nanosec)

    @classmethod
    def from_message(cls, message: JointTrajectory) -> JointTrajectoryData:
        """Take the fields of a ``JointTrajectory`` message."""
        stamp = message.header.stamp
        return cls(stamp.sec, stamp.nanosec, tuple(message.joint_names),
                   [point.positions for point in message.points],
                   [(point.time_from_start.sec, point.time_from_start.nanosec)
                    for point in message.points])


class JointTrajectoryReader:
    """
    Reads serialised ``trajectory_msgs/JointTrajectory`` messages (positions and times only).

    As :class:`JointStateReader`: when frame id, joint names, point count and every point's
    array lengths are those of the previous message (one generator), a single unpack prepared
    for that layout reads all points (~10 µs for 51 points; rclpy's Python message of them
    costs ~0.3 ms). Keep one reader per subscription.
    """

    def __init__(self) -> None:
        self._length = -1
        self._head = b''                   # bytes 12.. (frame id, names, point count)
        self._names: tuple[str, ...] = ()
        self._points: struct.Struct | None = None
        self._counts: Callable[[tuple], tuple] | None = None
        self._expected: tuple[int, ...] = ()
        self._position_at: list[int] = []  # index of each point's first position
        self._positions = 0                # positions per point
        self._seconds: Callable[[tuple], tuple] | None = None
        self._nanoseconds: Callable[[tuple], tuple] | None = None

    def __call__(self, data: bytes) -> JointTrajectoryData:
        """Return the fields of ``data`` (ValueError if unreadable)."""
        if len(data) == self._length and data.startswith(self._head, 12) and \
                data[:2] == CDR_LE:
            values = self._points.unpack_from(data, 12 + len(self._head))
            if self._counts(values) == self._expected:
                sec, nanosec = _STAMP.unpack_from(data, 4)
                count = self._positions
                return JointTrajectoryData(
                    sec, nanosec, self._names, [values[i:i + count] for i in self._position_at],
                    list(zip(self._seconds(values), self._nanoseconds(values))))
        return self._read_anew(data)

    def _read_anew(self, data: bytes) -> JointTrajectoryData:
        self._length = -1
        try:
            reader = CdrReader(data)
            sec, nanosec = reader.stamp()
            reader.string()                # frame_id
            names = tuple(reader.strings())
            points = reader.uint32()
            start = reader.offset
            positions, offsets, counts = [], [], set()
            for _ in range(points):
                arrays = reader.float64s(), reader.float64s(), reader.float64s(), \
                    reader.float64s()
                positions.append(arrays[0])
                offsets.append(reader.stamp())      # Duration: int32 sec, uint32 nanosec
                counts.add(tuple(len(array) for array in arrays))
        except (ValueError, struct.error, UnicodeDecodeError):
            return JointTrajectoryData.from_message(deserialized(data, JointTrajectory))
        if reader.offset == len(data) and len(counts) == 1:   # one layout for every point
            self._keep(data, start, names, points, counts.pop())
        return JointTrajectoryData(sec, nanosec, names, positions, offsets)

    def _keep(self, data: bytes, start: int, names: tuple[str, ...], points: int,
              counts: tuple[int, ...]) -> None:
        layout, offset, index = '<', start, 0
        count_at, position_at, seconds_at = [], [], []
        for _ in range(points):
            for number, count in enumerate(counts):
                pad = -offset & 3
                layout += f'{pad}xI'
                offset += pad + 4
                count_at.append(index)
                index += 1
                if number == 0:
                    position_at.append(index)
                if count:
                    pad = (4 - offset) & 7
                    layout += f'{pad}x{count}d'
                    offset += pad + 8 * count
                    index += count
            pad = -offset & 3
            layout += f'{pad}xiI'
            offset += pad + 8
            seconds_at.append(index)
            index += 2
        self._length, self._head, self._names = len(data), data[12:start], names
        self._points = struct.Struct(layout)
        self._counts, self._expected = _items(count_at), tuple(counts) * points
        self._position_at, self._positions = position_at, counts[0]
        self._seconds = _items(seconds_at)
        self._nanoseconds = _items([i + 1 for i in seconds_at])


def _labelled_layout(reader: CdrReader) -> str | None:
    """Read a ``MultiArrayLayout``; return the label of its first dim (None without one)."""
    dimensions = reader.uint32()
    label = None
    for index in range(dimensions):
        text = reader.string()
        reader.uint32(), reader.uint32()          # size, stride
        if index == 0:
            label = text
    reader.uint32()                               # data_offset
    return label


def _labelled_fields(reader: CdrReader) -> tuple[str | None, tuple[float, ...]]:
    return _labelled_layout(reader), reader.float64s()


def read_labelled_cdr(data: bytes) -> tuple[str | None, tuple[float, ...]]:
    """
    Return ``layout.dim[0].label`` (None without a dim) and ``data`` of a ``Float64MultiArray``.

    ValueError if the bytes are unreadable.
    """
    return read_message(
        data, Float64MultiArray, _labelled_fields,
        lambda message: (message.layout.dim[0].label if message.layout.dim else None,
                         tuple(message.data)))


class LabelledArrayReader:
    """
    Reads serialised labelled ``Float64MultiArray`` messages as :func:`read_labelled_cdr` does.

    As :class:`JointStateReader`: when the layout (labels, sizes) and the data length are
    those of the previous message, one prepared unpack reads the data. One per subscription.
    """

    def __init__(self) -> None:
        self._length = -1
        self._head = b''                   # bytes 4.. up to the data: layout, data_offset
        self._label: str | None = None
        self._data: struct.Struct | None = None
        self._count = 0

    def __call__(self, data: bytes) -> tuple[str | None, tuple[float, ...]]:
        """Return ``layout.dim[0].label`` and ``data`` (ValueError if unreadable)."""
        if len(data) == self._length and data.startswith(self._head, 4) and \
                data[:2] == CDR_LE:
            values = self._data.unpack_from(data, 4 + len(self._head))
            if values[0] == self._count:
                return self._label, values[1:]
        self._length = -1
        try:
            reader = CdrReader(data)
            label = _labelled_layout(reader)
            start = reader.offset
            values = reader.float64s()
        except (ValueError, struct.error, UnicodeDecodeError):
            return read_labelled_cdr(data)  # rclpy's deserialiser reads it, or ValueError
        if reader.offset == len(data):      # exactly one message: keep its layout
            self._length, self._head, self._label = len(data), data[4:start], label
            self._data, self._count = _arrays_struct(start, (len(values),)), len(values)
        return label, values


#: Highest SCHED_FIFO priority a node may ask for: leaves 99 to the kernel's own threads.
MAX_REALTIME_PRIORITY = 98


def apply_realtime_priority(node: Node) -> int:
    """
    Put every thread of this process under ``SCHED_FIFO`` at the node's ``realtime_priority``.

    Declares the read-only parameter ``realtime_priority`` (0, the default: leave the
    scheduling alone). As ros2_control's controller manager does for its loop, a priority
    > 0 lets the joint's critical path (``joint_sim`` and ``mvc_controller``) preempt ordinary
    processes, so a busy machine adds no scheduling delay to the loop. Every thread is set,
    the executor's and the DDS threads (created by ``rclpy.init``) alike; threads they start
    later inherit the policy. Without the right (``CAP_SYS_NICE`` or an ``rtprio`` limit in
    ``/etc/security/limits.conf``) the node logs one warning and runs as before.

    Returns
    -------
    int
        The priority in force (0 when off or refused).

    """
    descriptor = ParameterDescriptor(
        description='SCHED_FIFO priority of every thread of the process (0: not changed; '
                    'needs CAP_SYS_NICE or an rtprio limit)',
        read_only=True,
        integer_range=[IntegerRange(from_value=0, to_value=MAX_REALTIME_PRIORITY, step=1)])
    priority = node.declare_parameter('realtime_priority', 0, descriptor).value
    if priority == 0:
        return 0
    threads = [int(tid) for tid in os.listdir('/proc/self/task')] if os.path.isdir(
        '/proc/self/task') else [0]
    try:
        for thread in threads:
            try:
                os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                pass                    # a thread that ended meanwhile
    except (PermissionError, AttributeError, OSError) as error:
        node.get_logger().warning(
            f'realtime_priority {priority} not applied ({error}): running under the default '
            'scheduler (needs CAP_SYS_NICE or an rtprio limit)')
        return 0
    node.get_logger().info(f'SCHED_FIFO priority {priority} on {len(threads)} thread(s)')
    return priority


def freeze_startup_objects() -> None:
    """
    Move every object alive now out of the cyclic garbage collector's reach (``gc.freeze``).

    Call once before the loop runs (``gc.unfreeze`` undoes it). rclpy, numpy and the nodes
    leave about 80 000 long-lived objects; a full (generation 2) collection scans them all,
    20-125 ms measured here, which stalls a 100 Hz loop for several periods (and a 0.2 s
    watchdog can trip). Frozen, they are never scanned again: a full collection then costs what
    the loop itself allocated since.
    """
    gc.collect()
    gc.freeze()


def run_node(executable: str, make_node: Callable[[], Node], args: list[str] | None = None,
             startup_errors: tuple[type[BaseException], ...] = (ValueError,),
             spin: Callable[[Node], None] = spin_events) -> int:
    """
    Run one node as a console script: the ``main()`` shared by every pam_manipulator node.

    ros2/demos talker style: :func:`prepare_ros_environment`, ``rclpy.init``, spin until
    SIGINT, SIGTERM or shutdown, clean up in ``finally``.

    Parameters
    ----------
    executable : str
        Console-script name, the prefix of the error line.
    make_node : callable
        Builds the node; raising one of ``startup_errors`` there (a parameter outside its
        range, a malformed model file) prints one line on stderr and returns exit code 2.
    args : list of str, optional
        Command line for ``rclpy.init`` (``--ros-args ...``); an unreadable ``--params-file``
        or malformed ``--ros-args`` is also one line and exit code 2.
    startup_errors : tuple of exception types
        What counts as bad input at start (``ParameterException`` is always included).
    spin : callable
        Spins the node until it is done (default :func:`spin_events`).

    Returns
    -------
    int
        0 on a normal end (including a signal), 2 on bad input at start.

    """
    command_line = list(sys.argv[1:] if args is None else args)
    own_arguments = command_line[:command_line.index('--ros-args')] if (
        '--ros-args' in command_line) else command_line
    if {'-h', '--help'} & set(own_arguments):
        print(_usage(executable, make_node))
        return 0
    prepare_ros_environment()
    try:
        rclpy.init(args=args)
    except RCLError as error:
        print(f'{executable}: error: bad arguments: {_one_line(error)}', file=sys.stderr)
        return 2
    node = None
    # Before the node exists: freezing takes a full collection (~50 ms), and between the node's
    # start-up log and its spin a signal would find an executor half built.
    freeze_startup_objects()
    try:
        try:
            node = make_node()
            apply_realtime_priority(node)
        except (ParameterException, *startup_errors) as error:
            print(f'{executable}: error: {_one_line(error)}', file=sys.stderr)
            return 2
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # A signal between two waits makes rclpy's next wait set (or a callback's rcl call)
        # fail with RCLError instead of ExternalShutdownException; once the context is shut
        # down that is the normal end, while the context is valid it is a fault.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _usage(executable: str, make_node: Callable[[], Node]) -> str:
    summary = (inspect.getdoc(make_node) or '').split('\n\n')[0]
    return (f'usage: {executable} [--ros-args [--params-file FILE] [-p NAME:=VALUE] '
            f'[-r __ns:=/NS]]\n\n'
            f'{summary}\n\n'
            f'Parameters, with units and ranges: params/{executable}.yaml (installed under\n'
            f'share/pam_manipulator/params/), msg_conventions.md, or `ros2 param describe` on\n'
            f'the running node. Topics are relative: -r __ns:=/pam moves them.')


def _one_line(error: BaseException) -> str:
    return ' '.join(str(error).split())
