"""The ``bag_recorder`` node: record topics as they are (raw CDR) into a rosbag2 with rosbags."""

from __future__ import annotations

import importlib
import queue
import signal
import sqlite3
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from pam_identify.bag_repair import flush_writer
from pam_sim.parameters import spec
from pam_sim.ros_common import Topics, declare_config, run_node, spin_single_threaded

__all__ = ['BagRecorderNode', 'RecorderError', 'RecorderTiming', 'DEFAULT_TOPICS',
           'OPTIONAL_TOPICS', 'main']

DEFAULT_TOPICS = (Topics.JOINT_STATES, Topics.VALVE_COMMAND, Topics.VALVE_APPLIED,
                  Topics.REFERENCE, Topics.ARX_PARAMS)
# Recorded too when some node publishes them (ground truth and diagnostics for reports).
OPTIONAL_TOPICS = (Topics.PRESSURE_AGONIST, Topics.PRESSURE_ANTAGONIST, Topics.LOAD_TORQUE,
                   Topics.ESTIMATOR_DIAGNOSTICS, Topics.CONTROLLER_DIAGNOSTICS)
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
# Reliable and deep: the recorder must not drop what a reliable publisher offers in a burst.
RECORDER_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
# Range of flush_period [s]: what a SIGKILL or a power loss may cost at most, in wall time.
FLUSH_PERIOD_RANGE = (0.01, 60.0)
# Range of discovery_period [s]: 0 would search the graph in a busy loop.
DISCOVERY_PERIOD_RANGE = (0.01, 60.0)
# Failures of the disk (full, I/O error), which may pass: counted, warned, writing goes on.
# Any other exception from the rosbags writer means it is unusable: writing stops.
TRANSIENT_ERRORS = (OSError, sqlite3.OperationalError)
WARNING_THROTTLE = 5.0   # s between two warnings of the same failure


class RecorderError(ValueError):
    """A recorder parameter is unusable (the message names the value)."""


def _message_class(type_name: str) -> Any:
    """Return the rclpy message class of ``pkg/msg/Name``."""
    try:
        package, kind, name = type_name.split('/')
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise RecorderError(f'unknown message type {type_name!r} '
                            '(expected pkg/msg/Name of an installed package)') from None


@dataclass(frozen=True)
class RecorderTiming:
    """The recorder's periods (read-only parameters, wall clock)."""

    discovery_period: float = field(default=0.2, metadata=spec(
        's', 'how often the graph is searched for the topics still missing (wall clock)',
        *DISCOVERY_PERIOD_RANGE))
    flush_period: float = field(default=1.0, metadata=spec(
        's', 'what is recorded reaches the disk at most this long after it arrived (mcap chunk '
        'closed, sqlite3 transaction committed), the most a SIGKILL or power loss can cost '
        '(wall clock)', *FLUSH_PERIOD_RANGE))


class BagWriterThread:
    """
    A rosbags ``Writer`` owned by one thread, fed through a queue.

    The sqlite3 storage may only be used from the thread that opened it, and the executor
    calling the subscriptions is not necessarily the thread that built the node; a writer
    thread serves both storages alike and keeps disk I/O out of the callbacks. What it has
    written is put on disk (:func:`~pam_identify.bag_repair.flush_writer`) at most
    ``flush_period`` [s, wall clock] after it was written, so a SIGKILL or a power loss costs
    at most that much of the recording (``pam_identify reindex`` makes such a bag complete).

    A failure never stops the recording silently: a failed flush (disk full, I/O error) is
    counted and retried one ``flush_period`` later while writing goes on; a failed write of
    one message is counted and that message lost; any other error of the rosbags writer makes
    it unusable (``unusable`` set, later messages dropped). Each failure is passed at once to
    ``report(kind, text)``, kind one of ``'flush'``, ``'write'``, ``'add'``, ``'unusable'``.
    """

    def __init__(self, path: Path, storage: StoragePlugin, typestore: Any,
                 flush_period: float = 1.0,
                 report: Callable[[str, str], None] | None = None) -> None:
        self.counts: dict[str, int] = {}
        self.flushes = 0
        self.flush_failures = 0
        self.write_failures = 0
        self.last_failure: str | None = None    # the latest failure, as 'what: Error: text'
        self.unusable: str | None = None        # set once the writer is beyond use
        self._report = report
        self._typestore = typestore
        self._flush_period = flush_period
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._closed = False
        self._close_lock = threading.Lock()
        opened = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, args=(path, storage, opened),
                                        name='bag_writer', daemon=True)
        self._thread.start()
        failure = opened.get()
        if failure is not None:
            self._thread.join()
            raise RecorderError(f'cannot create bag {str(path)!r}: {failure}')

    @property
    def closed(self) -> bool:
        """Tell whether :meth:`close` has run."""
        return self._closed

    def add_connection(self, topic: str, type_name: str) -> None:
        """Queue a new topic ``topic`` of message type ``type_name`` (pkg/msg/Name)."""
        self._queue.put(('add', topic, type_name))

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Queue one CDR message of ``topic`` logged at ``stamp_ns`` [ns]."""
        if not self._closed:
            self._queue.put(('write', topic, stamp_ns, data))

    def close(self) -> bool:
        """Write what is queued, close the bag, join the thread; False if already closed."""
        with self._close_lock:
            if self._closed:
                return False
            self._closed = True
        self._queue.put(('close',))
        self._thread.join()
        return True

    def failures_line(self) -> str:
        """Say what failed so far, for the closing line ('' when nothing did)."""
        parts = [f'{n} {what} failed' for n, what in (
            (self.flush_failures, 'flush(es)'), (self.write_failures, 'write(s)')) if n]
        if self.unusable:
            parts.append(f'writer unusable, messages after it lost: {self.unusable}')
        elif parts:
            parts.append(f'last: {self.last_failure}')
        return ', '.join(parts)

    def _run(self, path: Path, storage: StoragePlugin, opened: queue.SimpleQueue) -> None:
        try:
            writer = Writer(path, version=9, storage_plugin=storage)
            writer.open()
        except Exception as error:  # noqa: BLE001 - reported to the constructor
            opened.put(str(error))
            return
        opened.put(None)
        connections: dict[str, Any] = {}
        flush_at = None        # monotonic time [s] by which the oldest unflushed item is flushed
        try:
            while True:
                try:
                    item = self._queue.get(timeout=None if flush_at is None else max(
                        0.0, flush_at - time.monotonic()))
                except queue.Empty:
                    item = None
                if flush_at is not None and time.monotonic() >= flush_at:
                    # a failed flush is retried one period later, writes or not meanwhile
                    flush_at = None if self._flush(writer) else (
                        time.monotonic() + self._flush_period)
                if item is None:
                    continue
                if item[0] == 'close':
                    break
                if self.unusable is not None:
                    continue
                if flush_at is None:
                    flush_at = time.monotonic() + self._flush_period
                self._apply(writer, connections, item)
        finally:
            try:
                writer.close()
            except Exception as error:  # noqa: BLE001 - said in the closing line
                self._fail('unusable', f'closing the bag failed: {type(error).__name__}: '
                                       f'{error}')

    def _apply(self, writer: Writer, connections: dict[str, Any], item: tuple) -> None:
        """Add a connection or write a message; a failure is counted and reported."""
        kind, topic = item[0], item[1]
        try:
            if kind == 'add':
                connections[topic] = writer.add_connection(
                    topic, item[2], typestore=self._typestore)
                self.counts[topic] = 0
            elif topic in connections:
                writer.write(connections[topic], item[2], item[3])
                self.counts[topic] += 1
            else:      # its add_connection failed (reported then)
                self.write_failures += 1
        except Exception as error:  # noqa: BLE001 - keep the bag closable
            text = f'{kind} {topic} failed: {type(error).__name__}: {error}'
            if kind == 'add':
                self._fail('add', text + ' (the topic is not recorded)')
            elif isinstance(error, TRANSIENT_ERRORS):
                self.write_failures += 1
                self._fail('write', text)
            else:
                self._fail('unusable', text)

    def _flush(self, writer: Writer) -> bool:
        """Put what was written on disk; False (counted, reported) when that failed."""
        try:
            flush_writer(writer)
        except TRANSIENT_ERRORS as error:
            self.flush_failures += 1
            self._fail('flush', f'flush failed: {type(error).__name__}: {error}')
            return False
        except Exception as error:  # noqa: BLE001 - keep the bag closable
            self.flush_failures += 1
            self._fail('unusable', f'flush failed: {type(error).__name__}: {error}')
            return False
        self.flushes += 1
        return True

    def _fail(self, kind: str, text: str) -> None:
        """Record a failure of ``kind`` (add, flush, write, unusable) and report it."""
        self.last_failure = text
        if kind == 'unusable':
            if self.unusable is not None:
                return
            self.unusable = text
        if self._report is not None:
            try:
                self._report(kind, f'{text} ({self.flush_failures} flush(es), '
                                   f'{self.write_failures} write(s) failed so far)')
            except Exception:  # noqa: BLE001,S110 - a report must not stop the writer
                pass


class BagRecorderNode(Node):
    """
    Record ``topics`` (and ``optional_topics`` when published) into the bag ``output``.

    Subscriptions are raw (the CDR bytes are written as they arrive), reliable, and the log
    time of each message is this node's clock (simulation time under ``use_sim_time``). A
    topic whose type is not given in ``types`` is subscribed as soon as a publisher of it
    appears in the graph; if that type is not installed here, the topic is not recorded (one
    warning) and the others are, as before. :meth:`close` (called on shutdown, by
    ``destroy_node`` and by ``main``'s ``finally``) writes the metadata, after which the bag is
    complete.

    Attributes
    ----------
    message_count : dict[str, int]
        Messages written so far, per resolved topic name.
    bag_path : pathlib.Path
        The bag directory.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('bag_recorder', **kwargs)
        text = ParameterDescriptor
        topics = self.declare_parameter('topics', list(DEFAULT_TOPICS), text(
            description='topics to record (relative names resolve in the node namespace)',
            read_only=True)).value
        optional = self.declare_parameter('optional_topics', list(OPTIONAL_TOPICS), text(
            description='topics recorded too when a publisher of them appears',
            read_only=True)).value
        types = self.declare_parameter('types', Parameter.Type.STRING_ARRAY, text(
            description='message types parallel to topics (pkg/msg/Name); an empty entry or '
                        'no list at all: discovered from the graph', read_only=True)).value
        output = self.declare_parameter('output', '', text(
            description='bag directory to create (must not exist); empty: '
                        'bag_<unix time> in the working directory', read_only=True)).value
        storage = self.declare_parameter('storage', 'mcap', text(
            description='storage plugin (one of: mcap, sqlite3)', read_only=True)).value
        timing = declare_config(self, RecorderTiming(), read_only=True)
        flush_period = timing.flush_period
        if storage not in STORAGES:
            raise RecorderError(f'storage must be one of mcap, sqlite3, got {storage!r}')
        types = list(types or [])
        if types and len(types) != len(topics):
            raise RecorderError(f'types has {len(types)} entries but topics has {len(topics)}')
        if not output:
            output = f'bag_{self.get_clock().now().nanoseconds // 1_000_000_000}'
        self.bag_path = Path(output)
        if self.bag_path.exists():
            raise RecorderError(f'output {str(self.bag_path)!r} exists; give a new directory')
        wanted = {self.resolve_topic_name(t): (types[i] if types else '')
                  for i, t in enumerate(topics)}
        for name in optional:
            wanted.setdefault(self.resolve_topic_name(name), '')
        self._pending = {name: type_ for name, type_ in wanted.items() if not type_}
        # topic -> the graph's types of it that are not installed here (warned once)
        self._unresolved: dict[str, tuple[str, ...]] = {}
        for type_name in filter(None, wanted.values()):
            _message_class(type_name)  # refuse an unknown type before creating the bag
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._recording: dict[str, Any] = {}
        self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = BagWriterThread(self.bag_path, STORAGES[storage], self._typestore,
                                       flush_period, self._report_failure)
        for name, type_name in wanted.items():
            if type_name:
                self._subscribe(name, type_name)
        self._discovery = self.create_timer(timing.discovery_period, self._discover,
                                            clock=rclpy.clock.Clock())
        self._discover()
        self.context.on_shutdown(lambda: self.close(at_shutdown=True))
        self.get_logger().info(
            f'recording {len(wanted)} topic(s) into {self.bag_path} ({storage}, on disk '
            f'every {flush_period:g} s)')

    @property
    def closed(self) -> bool:
        """Tell whether the bag is complete: no more messages are written to it."""
        return self._writer.closed

    @property
    def message_count(self) -> dict[str, int]:
        """Messages written so far, per resolved topic name."""
        return dict(self._writer.counts)

    def _report_failure(self, kind: str, text: str) -> None:
        """Say at once (called by the writer thread) that writing the bag failed."""
        logger = self.get_logger()
        if kind == 'unusable':
            logger.error(f'bag {self.bag_path}: the writer is unusable, NOTHING MORE IS '
                         f'RECORDED: {text}')
        elif kind == 'add':
            logger.error(f'bag {self.bag_path}: {text}')
        elif kind == 'flush':
            logger.warning(f'bag {self.bag_path}: {text}; retried every flush_period, recording '
                           'goes on (what is not flushed is lost if the recorder dies)',
                           throttle_duration_sec=WARNING_THROTTLE)
        else:
            logger.warning(f'bag {self.bag_path}: {text}; that message is lost, recording goes '
                           'on', throttle_duration_sec=WARNING_THROTTLE)

    def _discover(self) -> None:
        """Subscribe each missing topic a publisher now offers in a type installed here."""
        if not self._pending:
            return
        for name, types in self.get_topic_names_and_types():
            types = tuple(types)
            if name not in self._pending or not types or self._unresolved.get(name) == types:
                continue
            for type_name in types:
                try:
                    message_class = _message_class(type_name)
                except RecorderError:
                    continue
                del self._pending[name]
                self._unresolved.pop(name, None)
                self._subscribe(name, type_name, message_class)
                break
            else:
                # Searched again only when the graph offers other types for it.
                if name not in self._unresolved:
                    self.get_logger().warning(
                        f'{name} is not recorded: its type {", ".join(types)} is not '
                        'installed here (expected pkg/msg/Name of an installed package); '
                        'the other topics are')
                self._unresolved[name] = types

    def _subscribe(self, name: str, type_name: str, message_class: Any = None) -> None:
        if message_class is None:
            message_class = _message_class(type_name)
        self._writer.add_connection(name, type_name)

        def record(data: bytes, topic: str = name) -> None:
            self._writer.write(topic, self.get_clock().now().nanoseconds, data)

        self._recording[name] = self.create_subscription(
            message_class, name, record, RECORDER_QOS, raw=True)
        self.get_logger().info(f'recording {name} [{type_name}]')

    def close(self, at_shutdown: bool = False) -> None:
        """
        Close the bag (idempotent): writes the metadata, so the bag is complete.

        ``at_shutdown``: the context is shut down already (SIGINT, SIGTERM): the closing line
        goes to stderr, since a log call would also try ``/rosout`` and rcl would print that
        it failed.
        """
        if not self._writer.close():
            return
        counts = self._writer.counts
        line = f'bag {self.bag_path} closed: {sum(counts.values())} message(s) ' + ', '.join(
            f'{topic}={count}' for topic, count in counts.items())
        if failures := self._writer.failures_line():
            line += f'; {failures}'
        # Not context.ok() here: on shutdown this runs with the context's lock held.
        if not at_shutdown:
            try:
                self.get_logger().info(line)
                return
            except Exception:  # noqa: BLE001 - logging torn down already: stderr then
                pass
        print(f'[bag_recorder] {line}', file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        # A signal shut the context down without its on_shutdown callbacks: close it here.
        self.close(at_shutdown=not self.context.ok())
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT, SIGTERM or shutdown; exit 2 on a bad parameter."""
    # rclpy's SIGINT handler shuts the context down (the bag closes, spin raises
    # ExternalShutdownException) and then calls the previous handler: make that a no-op, so
    # no KeyboardInterrupt can land in the middle of closing the bag.
    signal.signal(signal.SIGINT, lambda *_: None)
    # ValueError: a RecorderError, or a period outside its spec (declare_config)
    return run_node('bag_recorder', BagRecorderNode, args,
                    startup_errors=(ValueError, OSError), spin=spin_single_threaded)


if __name__ == '__main__':
    sys.exit(main())
