"""
Conventions every pam_manipulator node shares: environment, topic names, QoS, parameters.

This module and :mod:`pam_sim.cdr` (messages as CDR bytes) are the only ROS-facing helpers;
the algorithms import neither.
"""

from __future__ import annotations

import array
import contextlib
import dataclasses
import functools
import gc
import inspect
import math
import os
import signal
import sys
import tempfile
import threading
import time
from typing import Any, Callable, Iterator

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy._rclpy_pybind11 import RCLError, UnknownROSArgsError
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, qos_profile_sensor_data
from rclpy.utilities import remove_ros_args

from pam_sim.diagnostics import start_diagnostics
from pam_sim.parameters import check_value, near_miss

__all__ = ['prepare_ros_environment', 'SENSOR_QOS', 'RELIABLE_QOS', 'PUBLISHER_QOS',
           'declare_array', 'declare_config', 'quiet_after_shutdown', 'range_text',
           'refuse_invalid', 'run_node', 'spin_events', 'Topics', 'undeclared_overrides']


class Topics:
    """Relative topic names (``--ros-args -r __ns:=/pam`` moves them all)."""

    JOINT_STATES = 'joint_states'
    VALVE_COMMAND = 'valve_command'
    VALVE_APPLIED = 'valve_applied'
    PRESSURE_AGONIST = 'muscle_pressure/agonist'
    PRESSURE_ANTAGONIST = 'muscle_pressure/antagonist'
    LOAD_TORQUE = 'load_torque'
    GROUND_TRUTH = 'ground_truth/joint_states'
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
# The publisher of every topic of the loop (not /diagnostics): reliable, keeping its last 1000
# samples (10 s at 100 Hz) for a reliable reader that fell behind. A recorder whose process got
# no CPU for seconds (swap, an overloaded computer, SIGSTOP) asks for them once it runs again
# and loses none; with depth 10 it lost 292 of the 300 joint_states of a 3 s stop
# (test_a_recorder_without_cpu_for_seconds_loses_nothing). KEEP_LAST never blocks the
# publisher, and best-effort readers (the loop's joint_states) never ask for old samples.
PUBLISHER_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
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


#: Bounds of an IntegerRange standing for "no bound" (the int64 limits of the message).
_INT64_MIN, _INT64_MAX = -2 ** 63, 2 ** 63 - 1


def _number(value: float) -> str:
    """Write a bound exactly (``repr``: 0.0001, 3600.0, 3.141592653589793, 2147483647)."""
    return repr(value) if isinstance(value, int) else repr(float(value))


def range_text(meta: dict[str, Any]) -> str:
    """
    Say the range of a spec as :func:`~pam_sim.parameters.check_value` enforces it.

    For example ``'> 0.0 s and <= 3600.0 s'`` or ``'>= 0.5'``; ``''`` when the spec has no
    bound.
    """
    unit = meta.get('unit', '')
    suffix = f' {unit}' if unit else ''
    low, high = meta.get('minimum'), meta.get('maximum')
    parts = []
    if low is not None:
        parts.append(f'{">" if meta.get("exclusive_minimum") else ">="} {_number(low)}{suffix}')
    if high is not None:
        parts.append(f'<= {_number(high)}{suffix}')
    return ' and '.join(parts)


def _descriptor(name: str, value: Any, meta: dict[str, Any],
                read_only: bool = False) -> ParameterDescriptor:
    """
    Build the descriptor ``ros2 param describe`` shows for a spec'd field.

    Every bounded number gets its range as ``additional_constraints`` text; an int also as an
    ``IntegerRange``, a float as a ``FloatingPointRange`` where that states the spec exactly
    (a missing bound is ±inf), not for an exclusive minimum (a range includes its ends).
    ``refuse_invalid`` enforces the spec either way.
    """
    unit = meta.get('unit', '')
    text = meta.get('description', '') + (f' [{unit}]' if unit else '')
    if meta.get('choices'):
        text += f' (one of: {", ".join(meta["choices"])})'
    descriptor = ParameterDescriptor(name=name, description=text, read_only=read_only)
    low, high = meta.get('minimum'), meta.get('maximum')
    if isinstance(value, bool) or (low is None and high is None):
        return descriptor
    if isinstance(value, list):
        descriptor.additional_constraints = f'each element {range_text(meta)}'
        return descriptor
    if not isinstance(value, (int, float)):
        return descriptor
    descriptor.additional_constraints = range_text(meta)
    if isinstance(value, int):
        first = _INT64_MIN if low is None else (
            math.floor(low) + 1 if meta.get('exclusive_minimum') else math.ceil(low))
        last = _INT64_MAX if high is None else math.floor(high)
        descriptor.integer_range = [IntegerRange(from_value=first, to_value=last, step=1)]
    elif not (low is not None and meta.get('exclusive_minimum')):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if low is None else float(low),
            to_value=math.inf if high is None else float(high), step=0.0)]
    return descriptor


def _plain(value: Any) -> Any:
    """
    Return a parameter value as :func:`~pam_sim.parameters.check_value` reads it.

    rclpy gives a double or integer array (from a params file, ``-p`` or ``set_parameters``)
    as an ``array.array``, which ``check_value`` would take for one non-numeric item and pass
    unchecked: a list then, so every element is held to the spec.
    """
    return list(value) if isinstance(value, array.array) else value


def declare_array(node: Node, name: str, kind: Parameter.Type,
                  descriptor: ParameterDescriptor) -> list[Any]:
    """
    Declare the array parameter ``name`` of type ``kind``, ``[]`` unless overridden.

    rclpy cannot take ``[]`` as a typed default (it reads it as a byte array), and a parameter
    declared with its type alone stays unset; a ``get_parameters`` request that names an unset
    parameter is answered with no value at all (``ros2 param dump`` then shows none of the
    node's), so an empty array is set here. Not for read-only descriptors (refused).
    """
    declared = node.declare_parameter(name, kind, descriptor)
    if declared.type_ == Parameter.Type.NOT_SET:
        node.set_parameters([Parameter(name, kind, [])])
    return list(node.get_parameter(name).value)


def declare_config(node: Node, config: Any, prefix: str = '', read_only: bool = False) -> Any:
    """
    Declare every spec'd field of dataclass ``config`` as a parameter; return the config read.

    Values come from ``--params-file`` / ``-p`` overrides, defaults from ``config``. Out-of-range
    values are refused (the exception names the parameter and the reason), here and later in
    ``set_parameters`` through :func:`refuse_invalid`. With ``read_only`` the parameters are
    read only (for settings a node uses once, at start).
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
        declared = node.declare_parameter(name, default,
                                          _descriptor(name, default, meta, read_only))
        value = _plain(declared.value)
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
            reason = check_value(parameter.name, _plain(parameter.value), meta)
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


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """
    Hold SIGINT and SIGTERM back while an executor is built (main thread; elsewhere nothing).

    A signal that shuts the context down in the middle of ``Executor.__init__`` leaves a half
    built ``SignalHandlerGuardCondition`` whose ``__del__`` prints an AttributeError traceback
    (rclpy 7.1; seen once in a CI run of the recorder's signal race test). Held, the signal is
    delivered right after, and the spin loop then sees the context shut down; a context a
    signal shut down before is not built upon at all (the same traceback).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


#: After a signal, a draining node spins on until its progress count has stood this long [s]...
DRAIN_QUIET = 1.0
#: ...or this long at most [s].
DRAIN_LIMIT = 5.0


def spin_then_drain(node: Node, stop: threading.Event,
                    progress: Callable[[Node, int], int]) -> None:
    """
    Spin until ``stop`` is set (by SIGINT or SIGTERM), then take what is already on its way.

    rclpy's own signal handler shuts the context down at once, and what the node's readers
    hold or DDS still delivers is lost: a recorder stopped right after its source lost the
    last messages of the run. Here the node spins on until ``progress(node, stop_ns)`` (the
    messages it took that were sent before ``stop_ns``, the wall-clock time of the signal)
    has not changed for :data:`DRAIN_QUIET`, at most :data:`DRAIN_LIMIT`.
    """
    with _signals_held():
        executor = _ShutdownSafeExecutor(context=node.context)
    try:
        executor.add_node(node)
        while not stop.is_set() and node.context.ok():
            executor.spin_once(timeout_sec=0.1)
        stop_ns = time.time_ns()
        last, since = progress(node, stop_ns), time.monotonic()
        end = since + DRAIN_LIMIT
        while node.context.ok() and time.monotonic() - since < DRAIN_QUIET \
                and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
            taken = progress(node, stop_ns)
            if taken != last:
                last, since = taken, time.monotonic()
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
    with _signals_held():
        if not node.context.ok():       # a signal came first: nothing to spin
            return
        executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    until = until if until is not None else Future()
    try:
        while node.context.ok() and not until.done():
            executor.spin_until_future_complete(until, timeout_sec=SHUTDOWN_POLL)
    finally:
        executor.shutdown()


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
             spin: Callable[[Node], None] = spin_events,
             drain: Callable[[Node, int], int] | None = None) -> int:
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
    drain : callable, optional
        ``drain(node, stop_ns)``: the messages the node took that were sent before the signal
        (wall clock [ns]). Given, SIGINT and SIGTERM do not shut the context down but end the
        spin, and :func:`spin_then_drain` takes what is on its way before the node is
        destroyed (``spin`` is then not used).

    Returns
    -------
    int
        0 on a normal end (including a signal), 2 on bad input at start.

    """
    command_line = list(sys.argv[1:] if args is None else args)
    try:
        # What is outside the --ros-args ... [--] blocks: before them or after a '--'.
        own_arguments = remove_ros_args(['', *command_line])[1:]
    except (RCLError, UnknownROSArgsError) as error:
        print(f'{executable}: error: bad arguments: {_one_line(error)}', file=sys.stderr)
        return 2
    if {'-h', '--help'} & set(own_arguments):
        print(_usage(executable, make_node))
        return 0
    if own_arguments:
        print(f'{executable}: error: unrecognized arguments: {" ".join(own_arguments)} (a node '
              f'takes ROS arguments only: {executable} --ros-args -p NAME:=VALUE ...; '
              f'{executable} --help)', file=sys.stderr)
        return 2
    prepare_ros_environment()
    stop = threading.Event()
    try:
        if drain is None:
            if threading.current_thread() is threading.main_thread():
                # rclpy's SIGINT handler shuts the context down, then calls the one before
                # it: a no-op, so no KeyboardInterrupt lands in a callback (the executor
                # logged it as FATAL, and rcl that /rosout was gone) or in the clean-up.
                signal.signal(signal.SIGINT, lambda *_: None)
            rclpy.init(args=args)
        else:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            for number in (signal.SIGINT, signal.SIGTERM):
                signal.signal(number, lambda *_: stop.set())
    except (RCLError, UnknownROSArgsError) as error:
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
            start_diagnostics(node)
        except (ParameterException, *startup_errors) as error:
            print(f'{executable}: error: {_one_line(error)}', file=sys.stderr)
            if node is not None and hasattr(node, 'abandon_start'):
                node.abandon_start()          # undo what it made (the recorder's empty bag)
            return 2
        for line in undeclared_overrides(node):
            node.get_logger().warning(line)
        if drain is None:
            spin(node)
        else:
            spin_then_drain(node, stop, drain)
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


def quiet_after_shutdown(callback: Callable[..., None]) -> Callable[..., None]:
    """
    Wrap a node's callback method so it ends quietly once a signal has shut the context down.

    SIGINT or SIGTERM shut the context down between any two lines of a running callback; its
    next ``publish`` then raises RCLError ("publisher's context is invalid"), which the
    executor would log as FATAL (and rcl that /rosout was gone) at a normal Ctrl-C. Raised
    while the context is still valid, the error is a fault and goes on.
    """
    @functools.wraps(callback)
    def guarded(node: Node, *args: Any) -> None:
        try:
            callback(node, *args)
        except RCLError:
            if node.context.ok():
                raise

    return guarded


def undeclared_overrides(node: Node) -> list[str]:
    """
    Return one line per parameter given to ``node`` that it does not declare (and so ignores).

    rclpy drops a ``-p`` or ``--params-file`` value whose name the node never declares,
    silently: ``-p mdoe:=lockstep`` would give a realtime run. A near miss of a declared name
    is named (``did you mean 'mode'?``).
    """
    # rclpy keeps the overrides it was given (command line, params files, the constructor's
    # parameter_overrides) in this attribute; it has no public accessor.
    given = getattr(node, '_parameter_overrides', {})
    declared = node.list_parameters([], 0).names
    lines = []
    for name in sorted(n for n in given if not node.has_parameter(n)):
        close = near_miss(name, declared)
        lines.append(f'parameter {name!r} is not one of {node.get_name()}\'s and is ignored'
                     + (f" (did you mean {close!r}?)" if close else ''))
    return lines


def _usage(executable: str, make_node: Callable[[], Node]) -> str:
    summary = (inspect.getdoc(make_node) or '').split('\n\n')[0]
    return (f'usage: {executable} [--ros-args [--params-file FILE] [-p NAME:=VALUE] '
            f'[-r __ns:=/NS]]\n\n'
            f'{summary}\n\n'
            f'Parameters, with units and ranges: params/{executable}.yaml (in the source tree;\n'
            f'share/pam_manipulator/params/ in a colcon install), msg_conventions.md, or\n'
            f'`ros2 param describe` on the running node. Topics are relative: -r __ns:=/pam\n'
            f'moves them.')


def _one_line(error: BaseException) -> str:
    return ' '.join(str(error).split())
