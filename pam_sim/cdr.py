"""
Messages as CDR bytes: templates to publish, readers for raw subscriptions (the loop's hot path).

rclpy converts every message between Python and C on publish and take, which costs more than
the rest of a lockstep step's node code; publishing pre-serialised bytes and reading the few
fields a node needs from the bytes a ``raw=True`` subscription hands over avoids both. What a
subscriber decodes is the message an ordinary publish sends (test/test_serialized_template.py).
"""

from __future__ import annotations

import functools
import operator
import struct
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

__all__ = ['SerializedTemplate', 'CdrReader', 'CDR_LE', 'read_message', 'deserialized',
           'read_float64', 'read_joint_state', 'read_labelled_cdr', 'JointStateData',
           'JointStateReader', 'JointTrajectoryData', 'JointTrajectoryReader',
           'LabelledArrayReader']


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

    @classmethod
    def float64(cls) -> SerializedTemplate:
        """Return the template of a ``std_msgs/Float64`` (no stamp): ``fill(data=value)``."""
        slot = cls.sentinels(1)
        return cls(Float64(data=slot[0]), {'data': slot}, stamped=False)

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
            if stamp_ns is None:
                raise ValueError('a stamped template needs stamp_ns')
            sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
            _STAMP.pack_into(self.data, 4, sec, nanosec)
        for name, group in values.items():
            offset = self._single.get(name)
            if offset is None:
                self._doubles[self._index[name]] = group
            else:
                if not isinstance(group, float):    # an int, a numpy scalar, one element
                    if np.ndim(group):
                        (group,) = group
                    group = float(group)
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

    ``fast`` reads little-endian CDR with a :class:`CdrReader`; bytes in another encoding go
    to ``rclpy.serialization.deserialize_message`` and ``convert`` turns that message into
    what ``fast`` returns. ValueError for bytes that cannot be read; malformed little-endian
    CDR is not handed on (rclpy's C deserialiser prints an unthrottled line to stderr for each
    message it refuses: a flood at 100 Hz).
    """
    try:
        return fast(CdrReader(data))
    except (ValueError, struct.error, UnicodeDecodeError) as err:
        return _not_fast(data, message_type, convert, err)


def _not_fast(data: bytes, message_type: type, convert: Callable[[Any], Any],
              error: Exception) -> Any:
    """
    Read what a fast reader could not (``error``: why it could not).

    Another encoding goes to rclpy's deserialiser (``convert`` turns its message into the fast
    reader's result); malformed little-endian CDR raises ValueError.
    """
    if data[:2] == CDR_LE:
        raise ValueError(f'unreadable {message_type.__name__} ({len(data)} bytes): '
                         f'{error}') from None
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


def _header(reader: CdrReader) -> tuple[int, int, tuple[str, ...]]:
    """Read ``std_msgs/Header`` and the joint names after it: ``(sec, nanosec, names)``."""
    sec, nanosec = reader.stamp()
    reader.string()                        # frame_id
    return sec, nanosec, tuple(reader.strings())


def _joint_state_fields(reader: CdrReader) -> JointStateData:
    return JointStateData(*_header(reader), reader.float64s(), reader.float64s(),
                          reader.float64s())


def read_joint_state(data: bytes) -> JointStateData:
    """Return the fields of a serialised ``sensor_msgs/JointState`` (ValueError if unreadable)."""
    return read_message(data, JointState, _joint_state_fields, JointStateData.from_message)


def _float64s_format(offset: int, count: int) -> tuple[str, int]:
    """``struct`` format of a float64 sequence serialised from byte ``offset``; its end."""
    pad = -offset & 3
    layout, offset = f'{pad}xI', offset + pad + 4           # the uint32 count
    if count:
        pad = (4 - offset) & 7
        layout, offset = layout + f'{pad}x{count}d', offset + pad + 8 * count
    return layout, offset


@functools.lru_cache(maxsize=32)
def _arrays_struct(start: int, counts: tuple[int, ...]) -> struct.Struct:
    """Unpack the float64 sequences of ``counts`` serialised from byte ``start``, counts first."""
    layout, offset = '<', start
    for count in counts:
        part, offset = _float64s_format(offset, count)
        layout += part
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
            sec, nanosec, names = _header(reader)
            start = reader.offset
            arrays = reader.float64s(), reader.float64s(), reader.float64s()
        except (ValueError, struct.error, UnicodeDecodeError) as err:
            return _not_fast(data, JointState, JointStateData.from_message, err)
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
            sec, nanosec, names = _header(reader)
            points = reader.uint32()
            start = reader.offset
            positions, offsets, counts = [], [], set()
            for _ in range(points):
                arrays = reader.float64s(), reader.float64s(), reader.float64s(), \
                    reader.float64s()
                positions.append(arrays[0])
                offsets.append(reader.stamp())      # Duration: int32 sec, uint32 nanosec
                counts.add(tuple(len(array) for array in arrays))
        except (ValueError, struct.error, UnicodeDecodeError) as err:
            return _not_fast(data, JointTrajectory, JointTrajectoryData.from_message, err)
        if reader.offset == len(data) and len(counts) == 1:   # one layout for every point
            self._keep(data, start, names, points, counts.pop())
        return JointTrajectoryData(sec, nanosec, names, positions, offsets)

    def _keep(self, data: bytes, start: int, names: tuple[str, ...], points: int,
              counts: tuple[int, ...]) -> None:
        layout, offset, index = '<', start, 0
        count_at, position_at, seconds_at = [], [], []
        for _ in range(points):
            for number, count in enumerate(counts):
                part, offset = _float64s_format(offset, count)
                layout += part
                count_at.append(index)
                if number == 0:
                    position_at.append(index + 1)
                index += 1 + count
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
    return read_message(data, Float64MultiArray, _labelled_fields, _labelled_from_message)


def _labelled_from_message(message: Float64MultiArray) -> tuple[str | None, tuple[float, ...]]:
    return (message.layout.dim[0].label if message.layout.dim else None, tuple(message.data))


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
        except (ValueError, struct.error, UnicodeDecodeError) as err:
            return _not_fast(data, Float64MultiArray, _labelled_from_message, err)
        if reader.offset == len(data):      # exactly one message: keep its layout
            self._length, self._head, self._label = len(data), data[4:start], label
            self._data, self._count = _arrays_struct(start, (len(values),)), len(values)
        return label, values
