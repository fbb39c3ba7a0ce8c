"""
Run pam_manipulator console scripts as subprocesses on a domain of their own, and watch them.

Every process started here gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, the test's own
``ROS_DOMAIN_ID``, ``ROS_LOG_DIR`` under the test's ``tmp_path`` and unbuffered output captured to
files. :class:`ProcessHarness` kills whatever is left at the end and removes the Fast DDS
shared-memory segments that appeared during the test and that no live process holds.
:class:`Observer` is an rclpy node in the test process, on a private context spun in a thread.
"""

from __future__ import annotations

import fcntl
import importlib.util
import itertools
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Iterable

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = REPO_ROOT / '.venv' / 'bin'

#: console script → the module whose ``main`` it runs (setup.py ``console_scripts``).
SCRIPT_MODULES = {
    'joint_sim': 'pam_sim.joint_sim_node',
    'mrls_estimator': 'pam_control.estimator_node',
    'mvc_controller': 'pam_control.controller_node',
    'trajectory_generator': 'pam_control.trajectory_node',
    'bag_recorder': 'pam_identify.bag_recorder_node',
    'pam_identify': 'pam_identify.cli',
}

SHM_DIR = Path('/dev/shm')
_SHM_PATTERN = re.compile(r'^(sem\.)?fastrtps_|^fast_datasharing')
_domain_counter = itertools.count()


def script_path(name: str) -> Path:
    """Find the console script ``name`` in the project's virtual environment (or beside python)."""
    for folder in (VENV_BIN, Path(sys.executable).parent):
        candidate = folder / name
        if candidate.exists():
            return candidate
    return VENV_BIN / name


def missing_scripts(names: Iterable[str]) -> list[str]:
    """Return the scripts among ``names`` that are absent or whose module has not landed yet."""
    missing = []
    for name in names:
        module = SCRIPT_MODULES.get(name)
        try:
            found = module is None or importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        if not script_path(name).exists() or not found:
            missing.append(f'{name} ({module})')
    return missing


def require_scripts(*names: str) -> None:
    """Skip the calling test when one of the console scripts (or its module) is missing."""
    missing = missing_scripts(names)
    if missing:
        pytest.skip('not landed yet: ' + ', '.join(missing))


def _udp_ports_in_use() -> set[int]:
    ports: set[int] = set()
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local = line.split()[1]
            ports.add(int(local.rsplit(':', 1)[1], 16))
    return ports


#: Domains nobody else here picks by default: the test fixtures, scripts/env.sh and the
#: experiment runner choose 10 + pid % 90, an unset ROS_DOMAIN_ID means 0. (100 is left out:
#: every stream of a run on it stalled 5-10 s in, several times, here.)
PRIVATE_DOMAINS = (1, 2, 3, 4, 5, 6, 7, 8, 9)


_held_domains: dict[int, IO[str]] = {}


def allocate_domain_id() -> int:
    """
    Pick a ROS domain id no participant on this machine is using, reserved for this process.

    Taken from :data:`PRIVATE_DOMAINS`, where the other test sessions of this machine do not
    go. A domain is skipped while any of its UDP ports (Fast DDS binds ``7400 + 250·id`` ..
    ``+ 249``) is bound, or while another process holds its lock file
    (``/tmp/pam_ros_domain_<id>.lock``, ``flock``); the lock is held until
    :func:`release_domain_id` or the end of the process, so a runner that stops and restarts
    its processes keeps its domain meanwhile.
    """
    in_use = _udp_ports_in_use()
    start = os.getpid() + next(_domain_counter)
    for offset in range(len(PRIVATE_DOMAINS)):
        domain = PRIVATE_DOMAINS[(start + offset) % len(PRIVATE_DOMAINS)]
        base = 7400 + 250 * domain
        if domain in _held_domains or any(base <= port < base + 250 for port in in_use):
            continue
        handle = open(Path(tempfile.gettempdir()) / f'pam_ros_domain_{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _held_domains[domain] = handle
        return domain
    raise RuntimeError(f'every domain of {PRIVATE_DOMAINS} is in use on this machine')


def release_domain_id(domain: int) -> None:
    """Give back a domain reserved by :func:`allocate_domain_id`."""
    handle = _held_domains.pop(domain, None)
    if handle is not None:
        handle.close()


def shm_segments() -> set[str]:
    """Names of the Fast DDS shared-memory segments in /dev/shm now."""
    try:
        return {name for name in os.listdir(SHM_DIR) if _SHM_PATTERN.match(name)}
    except OSError:
        return set()


def _segments_held_by_other_processes() -> set[str]:
    held: set[str] = set()
    own = str(os.getpid())
    for pid in os.listdir('/proc'):
        if not pid.isdigit() or pid == own:
            continue
        try:
            maps = Path(f'/proc/{pid}/maps').read_text()
        except OSError:
            maps = ''
        held.update(m.group(1) for m in re.finditer(r'/dev/shm/(\S+)', maps))
        try:
            fds = os.listdir(f'/proc/{pid}/fd')
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f'/proc/{pid}/fd/{fd}')
            except OSError:
                continue
            if target.startswith('/dev/shm/'):
                held.add(target[len('/dev/shm/'):].split(' ')[0])
    return held


def clean_shm(before: set[str]) -> list[str]:
    """
    Remove segments absent from ``before`` that no other live process maps or has open.

    Called once the test's subprocesses are reaped and its observer is closed: a segment this
    process still maps is then a killed subprocess's, which the observer opened to write to it
    (Fast DDS keeps it mapped until the process exits); unlinking the name leaves the mapping.
    """
    new = shm_segments() - before
    if not new:
        return []
    held = _segments_held_by_other_processes()
    removed = []
    for name in sorted(new - held):
        try:
            (SHM_DIR / name).unlink()
            removed.append(name)
        except OSError:
            pass
    return removed


@dataclass
class ManagedProcess:
    """One console script running as a subprocess, its output going to two files."""

    name: str
    popen: subprocess.Popen
    stdout_path: Path
    stderr_path: Path
    started: float = field(default_factory=time.monotonic)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        """Everything the process wrote so far, stdout then stderr."""
        text = ''
        for path in (self.stdout_path, self.stderr_path):
            try:
                text += path.read_text(errors='replace')
            except OSError:
                pass
        return text

    def wait_for_output(self, pattern: str, timeout: float) -> re.Match | None:
        """Wait until ``pattern`` (a regex) appears in the output; None on timeout or exit."""
        deadline = time.monotonic() + timeout
        regex = re.compile(pattern)
        while True:
            match = regex.search(self.output())
            if match or time.monotonic() > deadline:
                return match
            if not self.alive():
                return regex.search(self.output())
            time.sleep(0.05)

    def send(self, sig: int) -> None:
        if self.alive():
            self.popen.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig``, wait up to ``timeout`` s, then SIGKILL; return the exit code."""
        self.send(sig)
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            return self.popen.wait(timeout=10.0)

    def rss_kib(self) -> int | None:
        """Resident set size now [KiB] from /proc/PID/status (None once it has exited)."""
        try:
            for line in Path(f'/proc/{self.pid}/status').read_text().splitlines():
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
        except OSError:
            return None
        return None


class ProcessHarness:
    """
    Start, signal and reap console-script subprocesses of one test.

    Use as a context manager; on exit every process still running gets SIGINT, then SIGKILL,
    and the shared-memory segments the test left behind are removed.
    """

    def __init__(self, tmp_path: Path, domain_id: int | None = None) -> None:
        self.tmp_path = Path(tmp_path)
        self._own_domain = domain_id is None
        self.domain_id = allocate_domain_id() if domain_id is None else domain_id
        self.log_dir = self.tmp_path / 'ros_log'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.processes: list[ManagedProcess] = []
        self._shm_before = shm_segments()
        self.removed_segments: list[str] = []
        self._counts: dict[str, int] = {}

    def env(self, extra: dict[str, str] | None = None) -> dict[str, str]:
        """Build the environment for a subprocess: loopback, this test's domain, logs in tmp."""
        env = dict(os.environ)
        env.update({
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'ROS_DOMAIN_ID': str(self.domain_id),
            'ROS_LOG_DIR': str(self.log_dir),
            'PYTHONUNBUFFERED': '1',
            'PATH': f'{VENV_BIN}{os.pathsep}{env.get("PATH", "")}',
        })
        env.pop('ROS_LOCALHOST_ONLY', None)
        env.update(extra or {})
        return env

    def start(self, script: str, *args: str, ros_args: Iterable[str] = (),
              params: dict[str, Any] | None = None,
              params_files: Iterable[Path | str] = (),
              extra_env: dict[str, str] | None = None) -> ManagedProcess:
        """Start console script ``script`` with ``args`` and, after ``--ros-args``, the rest."""
        count = self._counts.get(script, 0)
        self._counts[script] = count + 1
        label = script if count == 0 else f'{script}.{count}'
        command = [str(script_path(script)), *args]
        ros = list(ros_args)
        for path in params_files:
            ros += ['--params-file', str(path)]
        for key, value in (params or {}).items():
            ros += ['-p', f'{key}:={_param_text(value)}']
        if ros:
            command += ['--ros-args', *ros]
        stdout_path = self.tmp_path / f'{label}.stdout'
        stderr_path = self.tmp_path / f'{label}.stderr'
        with open(stdout_path, 'wb') as out, open(stderr_path, 'wb') as err:
            popen = subprocess.Popen(command, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                     env=self.env(extra_env), cwd=self.tmp_path)
        process = ManagedProcess(label, popen, stdout_path, stderr_path)
        self.processes.append(process)
        return process

    def outputs(self) -> str:
        """All processes' output, labelled, for assertion messages."""
        return f'(domain {self.domain_id})\n' + '\n'.join(
            f'--- {p.name} (pid {p.pid}, rc {p.popen.poll()}) ---\n{p.output()[-3000:]}'
            for p in self.processes)

    def close(self) -> None:
        for process in self.processes:
            process.send(signal.SIGINT)
        deadline = time.monotonic() + 5.0
        for process in self.processes:
            try:
                process.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.popen.kill()
        for process in self.processes:
            try:
                process.popen.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                pass
        self.removed_segments = clean_shm(self._shm_before)
        if self._own_domain:
            release_domain_id(self.domain_id)

    def __enter__(self) -> ProcessHarness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    return str(value)


@dataclass
class Received:
    """One message the observer got: wall-clock receive time [s, monotonic] and the message."""

    time: float
    message: Any


class Observer:
    """
    An rclpy node in the test process, on a private context in ``domain_id``, spun in a thread.

    ``subscribe(topic, type)`` records every message with its receive time; ``publisher(...)``
    gives publishers for injecting input. :meth:`close` shuts the executor down and joins the
    thread, then the context.
    """

    def __init__(self, domain_id: int, name: str = 'fault_observer') -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.messages: dict[str, list[Received]] = {}
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def subscribe(self, topic: str, msg_type: type, qos: Any = None,
                  callback: Callable[[Any], None] | None = None) -> None:
        """Record every message on ``topic`` (reliable depth 1000 unless ``qos`` is given)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.messages.setdefault(topic, [])
        profile = qos or QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

        def on_message(message: Any) -> None:
            with self.lock:
                self.messages[topic].append(Received(time.monotonic(), message))
            if callback is not None:
                callback(message)

        self.node.create_subscription(msg_type, topic, on_message, profile)

    def publisher(self, topic: str, msg_type: type, depth: int = 100) -> Any:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        return self.node.create_publisher(
            msg_type, topic, QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))

    def received(self, topic: str, since: float = 0.0) -> list[Received]:
        """Return a copy of what arrived on ``topic`` at or after monotonic time ``since``."""
        with self.lock:
            return [r for r in self.messages.get(topic, []) if r.time >= since]

    def counts(self) -> dict[str, int]:
        """Messages received so far per topic (for failure messages)."""
        with self.lock:
            return {topic: len(messages) for topic, messages in self.messages.items()}

    def count(self, topic: str, since: float = 0.0) -> int:
        return len(self.received(topic, since))

    def wait_for(self, predicate: Callable[[], bool], timeout: float,
                 poll: float = 0.05) -> bool:
        """Poll ``predicate`` until it holds or ``timeout`` s pass; return whether it held."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return predicate()

    def wait_for_messages(self, topic: str, count: int = 1, timeout: float = 20.0,
                          since: float = 0.0) -> bool:
        return self.wait_for(lambda: self.count(topic, since) >= count, timeout)

    def call(self, client: Any, request: Any, timeout: float = 10.0,
             attempts: int = 3) -> Any:
        """
        Call a service from the test thread (the executor thread completes the future).

        ``wait_for_service`` sees the server's request reader only: a request sent before the
        server has matched this client's response reader gets an answer DDS drops (a known
        race of ROS 2 services), so an unanswered request is sent again, ``attempts`` times in
        ``timeout`` s. Only idempotent requests (get/set parameters) go through here.
        """
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {client.srv_name} not available after {timeout} s')
        for _ in range(attempts):
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _: done.set())
            if done.wait(timeout / attempts):
                return future.result()
            client.remove_pending_request(future)
        raise TimeoutError(f'no answer from {client.srv_name} within {timeout} s '
                           f'({attempts} requests)')

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=10.0)
        self.node.destroy_node()
        if self.context.ok():
            self._rclpy.shutdown(context=self.context)

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _parameter_value(value: Any) -> Any:
    from rcl_interfaces.msg import ParameterType, ParameterValue

    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, (list, tuple)):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                              double_array_value=[float(v) for v in value])
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(value))


class ParameterClient:
    """``/<node>/set_parameters`` and ``/<node>/get_parameters`` called from the observer."""

    def __init__(self, observer: Observer, node_name: str) -> None:
        from rcl_interfaces.srv import GetParameters, SetParameters

        self.observer = observer
        self._set = observer.node.create_client(SetParameters, f'/{node_name}/set_parameters')
        self._get = observer.node.create_client(GetParameters, f'/{node_name}/get_parameters')

    def set(self, name: str, value: Any) -> tuple[bool, str]:
        """Set one parameter; (successful, reason)."""
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters

        request = SetParameters.Request(
            parameters=[Parameter(name=name, value=_parameter_value(value))])
        result = self.observer.call(self._set, request, timeout=20.0).results[0]
        return result.successful, result.reason

    def get(self, name: str) -> Any:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        response = self.observer.call(self._get, GetParameters.Request(names=[name]),
                                      timeout=20.0)
        return parameter_value_to_python(response.values[0])


class PControllerRun:
    """
    ``mvc_controller`` as a P controller (``law: pid``, ``ki = kd = 0``), fed by the observer.

    :meth:`feed` holds the joint's reading at ``position`` against a constant reference and
    returns the ``valve_command`` values that came back.
    """

    def __init__(self, harness: ProcessHarness, observer: Observer,
                 start_held: bool = False) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        self.observer = observer
        self.process = harness.start('mvc_controller', params={
            'law': 'pid', 'pid.ki': 0.0, 'pid.kd': 0.0, 'start_held': start_held})
        observer.subscribe('valve_command', Float64)
        self.states = observer.publisher('joint_states', JointState)
        self.reference = observer.publisher('reference', JointState)
        self._step = 0

    def matched(self) -> bool:
        """Tell whether the controller subscribes both inputs and publishes its commands."""
        return (self.states.get_subscription_count() > 0
                and self.reference.get_subscription_count() > 0
                and self.observer.node.count_publishers('/valve_command') > 0)

    def feed(self, samples: int, reference: float = 0.1, position: float = 0.0,
             timeout: float = 10.0) -> list[float]:
        """Send ``samples`` at 100 Hz; return the commands [V] (waits for half of them)."""
        since = time.monotonic()
        for _ in range(samples):
            self._step += 1
            self.reference.publish(sample_state(reference, self._step))
            self.states.publish(sample_state(position, self._step))
            time.sleep(0.01)
        self.observer.wait_for_messages('valve_command', samples // 2, timeout=timeout,
                                        since=since)
        time.sleep(0.2)
        return [r.message.data for r in self.observer.received('valve_command', since=since)]


def sample_state(position: float, step: int, joint: str = 'pam_joint') -> Any:
    """Return a ``JointState`` of ``joint`` at ``position`` [rad], stamped 100 s + step · 10 ms."""
    from sensor_msgs.msg import JointState

    message = JointState(name=[joint], position=[position], velocity=[0.0], effort=[0.0])
    message.header.stamp.sec, message.header.stamp.nanosec = \
        100 + step // 100, (step % 100) * 10_000_000
    return message


def labelled(message: Any) -> dict[str, float]:
    """Return a labelled ``Float64MultiArray`` (``layout.dim[0].label`` names) as name -> value."""
    return dict(zip(message.layout.dim[0].label.split(','), message.data))


def stamp_seconds(message: Any) -> float:
    """``header.stamp`` of a stamped message [s]."""
    return message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec


def read_bag(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """
    Every message of the bag at ``path`` (rosbags AnyReader): topic → [(log time ns, msg)].

    Deserialises with the message definition's own reader, which tolerates Fast CDR's four
    padding bytes after an empty last sequence (RUNTIME.md).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    messages: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([Path(path)], default_typestore=store) as reader:
        for connection, log_time, raw in reader.messages():
            msgdef = store.get_msgdef(connection.msgtype)
            message = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, store)[0]
            messages.setdefault(connection.topic, []).append((log_time, message))
    return messages
