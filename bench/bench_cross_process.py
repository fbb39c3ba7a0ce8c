"""
Cross-process loop latency and the highest loop rate of the four node processes, beside a ping.

Run: ``.venv/bin/python bench/bench_cross_process.py [--quick] [--seconds 60]
[--rates 100,250,500,750,1000] [--law gpc] [--transport udp|default] [--profile 500]
[--realtime-priority 40]`` (``--quick``: 5 s per rate; ``--profile RATES``: py-spy samples the
nodes at those rates and the busiest functions of each are printed; ``pip install py-spy``;
``--realtime-priority N``: the observer, mvc_controller and joint_sim run under SCHED_FIFO at
N, N + 1 and N + 2, their ``realtime_priority`` parameter, as a lab runs the loop on a shared
computer).

Each rate is one run of the four console scripts from ``.venv/bin`` as separate processes:
``joint_sim`` (``mode: realtime``, PAM plant, ``pam.sample_time`` = Ts, RK4 sub-steps of about
1 ms), ``mrls_estimator``, ``mvc_controller`` (``law: gpc`` by default, adaptive) and
``trajectory_generator`` (``mode: step`` of height 0: the reference holds 0 rad). Every node
gets the Ts it needs: the model file (``model.sample_time``, read by estimator and controller)
comes from a least-squares ARX(2,2) fit of a 10 s PRBS run of ``PamJointPlant`` at that Ts,
``pid.sample_time`` and the generator's ``sample_time`` are set to Ts too.

An observer node (a subprocess started first, like the nodes: an observer on a thread of the
bench process discovered late joiners only after 20-120 s here, or never) records
``joint_states`` (header stamp and arrival), ``valve_command`` and ``controller_diagnostics``
(arrival), and saves them on SIGINT. Matching: the reference is 0, so the
controller's diagnostics ``error = r(t_k) - y(t_k)`` is exactly ``-position`` of the sample it
answered (noise makes every position distinct); the ``valve_command`` published in the same
callback is the last to arrive at or before that diagnostics message (within Ts); a sample
the tag misses falls back to arrival order (the first command to reach the observer after the
sample and before the next one; the output says how many were matched each way). The loop
latency of sample k is ``arrival(valve_command_k) - stamp(joint_states_k)``: the stamp is taken
by ``joint_sim`` right before it publishes, on the system clock this process reads too, so the
figure spans sim → controller → DDS back to a reader (about what joint_sim itself sees).

A missed period: a sample whose command is missing or arrived after the next sample's stamp (the
voltage then came late for that period), or a sample period more than 1.5 Ts (a late tick). The
baseline in every run is the raw one-way DDS latency of a bare ``std_msgs/Float64`` ping at
100 Hz from a separate process to the same observer (``data`` = send time). The machine's own
floor of missed periods is measured after each rate over the same window (``--no-timer-baseline``
skips it): a bare Python loop sleeping to absolute deadlines, and the same loop in C
(``bench/timer_floor.c``, built with the system's ``cc`` when there is one: clock_nanosleep to
absolute deadlines, SCHED_FIFO, memory locked), beside the CPU time the hypervisor stole from
the VM meanwhile (``/proc/stat``).

All processes run on loopback in a domain of their own (test/process_harness.py), with an
infinite participant lease (``LEASE_PROFILE``; an own ``FASTRTPS_DEFAULT_PROFILES_FILE`` takes
precedence); at the end of
each run they get SIGINT, then SIGKILL, and the Fast DDS shared-memory segments they left are
removed.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT / 'test'))

from process_harness import (ManagedProcess, ProcessHarness,  # noqa: E402
                             allocate_domain_id)

PING_TOPIC = 'bench_ping'
WARM_UP = 2.0          # s after the first valve_command before the window opens
DISCOVERY_TIMEOUT = 120.0   # s; discovery on this shared machine took from 0.2 s to over 20 s
PING_RATE = 100.0      # Hz
#: The generator's preview every 10th sample, as pam_experiment runs it (msg_conventions.md:
#: 41 samples ahead still cover GPC's N2 = 20); each preview is 51 points to deserialise.
PREVIEW_DECIMATION = 10
#: Fast DDS profile for every process of the bench: an infinite participant lease. With the
#: default 20 s lease, all streams of a run stopped 15-25 s after the start in several runs on
#: this shared machine; with this profile a 40 s run kept every stream, but later runs still
#: saw the streams stop after 3-16 s at load 7-10, so the lease is not the whole cause.
LEASE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="bench_cross_process" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>DURATION_INFINITY</sec></leaseDuration>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


def fit_model(sample_time: float, seconds: float = 10.0, seed: int = 0):
    """Least-squares ARX(2,2) of a ±0.2 V PRBS run (50 ms bits) of the PAM plant at Ts."""
    from pam_identify.least_squares import fit_least_squares
    from pam_identify.objective import ModelStructure
    from pam_sim.plant import PamJointParams, PamJointPlant

    params = replace(PamJointParams(), sample_time=sample_time,
                     integration_steps=integration_steps(sample_time))
    per_bit = max(1, int(round(0.05 / sample_time)))
    bits = np.random.default_rng(seed).choice([-0.2, 0.2], int(math.ceil(seconds / 0.05)))
    u = np.repeat(bits, per_bit)
    plant = PamJointPlant(params, seed=seed)
    # y[k] is the angle at t_k, u[k] the deviation held over [t_k, t_k+1): eq. 8's lag.
    y = np.array([plant.reset().position] + [plant.step(5.0 + v).position for v in u[:-1]])
    structure = ModelStructure(na=2, nb=2, sample_time=sample_time)
    return fit_least_squares(u, y, structure, delay=0).model


def integration_steps(sample_time: float) -> int:
    """RK4 sub-steps of about 1 ms (10 at Ts = 10 ms, the plant's default)."""
    return max(1, int(round(sample_time / 1e-3)))


@dataclass
class Records:
    """What the observer saw in one run (times in ns, system clock)."""

    states: list[tuple[int, float, int]] = field(default_factory=list)   # stamp, y, arrival
    commands: list[tuple[int, float]] = field(default_factory=list)     # arrival, V
    diagnostics: list[tuple[int, float, float]] = field(default_factory=list)  # arr, err, age
    pings: list[tuple[int, float]] = field(default_factory=list)        # arrival, sent [s]


class BenchObserver:
    """The observer's subscriptions on ``node``; everything goes into :attr:`records`."""

    def __init__(self, node) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, Float64MultiArray

        self.records = Records()
        self._labels: dict[str, int] | None = None
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(JointState, 'joint_states', self._on_state, qos)
        node.create_subscription(Float64, 'valve_command', self._on_command, qos)
        node.create_subscription(Float64MultiArray, 'controller_diagnostics',
                                 self._on_diagnostics, qos)
        node.create_subscription(Float64, PING_TOPIC, self._on_ping, qos)

    def _on_state(self, message) -> None:
        now = time.time_ns()
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        self.records.states.append((stamp, message.position[0], now))

    def _on_command(self, message) -> None:
        self.records.commands.append((time.time_ns(), message.data))

    def _on_diagnostics(self, message) -> None:
        now = time.time_ns()
        if self._labels is None:
            names = message.layout.dim[0].label.split(',')
            self._labels = {name: i for i, name in enumerate(names)}
        data = message.data
        self.records.diagnostics.append(
            (now, data[self._labels['error']], data[self._labels['model_age']]))

    def _on_ping(self, message) -> None:
        self.records.pings.append((time.time_ns(), message.data))

    def save(self, path: Path) -> None:
        """Write the records as an ``.npz`` file (ns as int64, values as float64)."""
        r = self.records
        np.savez(path,
                 state_stamps=np.array([s[0] for s in r.states], dtype=np.int64),
                 state_positions=np.array([s[1] for s in r.states], dtype=float),
                 state_arrivals=np.array([s[2] for s in r.states], dtype=np.int64),
                 command_arrivals=np.array([c[0] for c in r.commands], dtype=np.int64),
                 command_values=np.array([c[1] for c in r.commands], dtype=float),
                 diagnostic_arrivals=np.array([d[0] for d in r.diagnostics], dtype=np.int64),
                 diagnostic_errors=np.array([d[1] for d in r.diagnostics], dtype=float),
                 diagnostic_ages=np.array([d[2] for d in r.diagnostics], dtype=float),
                 ping_arrivals=np.array([p[0] for p in r.pings], dtype=np.int64),
                 ping_sent=np.array([p[1] for p in r.pings], dtype=float))


def load_records(path: Path) -> Records:
    """Read what :meth:`BenchObserver.save` wrote."""
    with np.load(path) as f:
        return Records(
            states=list(zip(f['state_stamps'].tolist(), f['state_positions'].tolist(),
                            f['state_arrivals'].tolist())),
            commands=list(zip(f['command_arrivals'].tolist(), f['command_values'].tolist())),
            diagnostics=list(zip(f['diagnostic_arrivals'].tolist(),
                                 f['diagnostic_errors'].tolist(),
                                 f['diagnostic_ages'].tolist())),
            pings=list(zip(f['ping_arrivals'].tolist(), f['ping_sent'].tolist())))


def observer_process(path: Path, priority: int) -> int:
    """
    Subprocess mode: record until SIGINT, then save to ``path``.

    Spins on the ``EventsExecutor`` as the nodes do (arrival is taken in the callbacks, so a
    slower executor would add to every latency), at SCHED_FIFO ``priority`` when > 0.

    Prints ``bench observer up`` once its node exists and ``bench ready <ns>`` (the arrival of
    the first valve_command) once commands, samples and pings all arrive.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from rclpy.parameter import Parameter

    from pam_sim.ros_common import apply_realtime_priority, prepare_ros_environment, spin_events

    prepare_ros_environment()
    rclpy.init()
    node = rclpy.create_node('bench_observer', parameter_overrides=[
        Parameter('realtime_priority', value=priority)])
    apply_realtime_priority(node)
    observer = BenchObserver(node)
    said = []

    def check() -> None:
        r = observer.records
        if not said and r.commands and r.states and r.pings:
            said.append(True)
            print(f'bench ready {r.commands[0][0]}', flush=True)

    node.create_timer(0.05, check)
    print('bench observer up', flush=True)
    try:
        spin_events(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        observer.save(path)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def cpu_seconds(pid: int) -> float | None:
    """Return utime + stime of a process [s] (None once it has gone)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def percentile_ms(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) * 1e-6 if values.size else math.nan


@dataclass
class RunResult:
    """Figures of one rate."""

    rate: float
    window: float = 0.0                 # s actually measured
    samples: int = 0
    achieved_rate: float = math.nan     # Hz over the window
    latency: np.ndarray = field(default_factory=lambda: np.zeros(0))   # ns, stamp based
    reader_latency: np.ndarray = field(default_factory=lambda: np.zeros(0))  # ns, arrivals
    tagged: int = 0                     # samples matched by the diagnostics tag
    unanswered: int = 0                 # samples with no matched command
    late_answers: int = 0               # commands after the next sample's stamp
    late_ticks: int = 0                 # periods > 1.5 Ts
    max_period_ms: float = math.nan
    model_age_p99: float = math.nan     # periods
    ping: np.ndarray = field(default_factory=lambda: np.zeros(0))      # ns one-way
    sim_counters: str = ''
    cpu: dict[str, float] = field(default_factory=dict)   # % of one core
    timer_late: int = -1                # bare timer loop: periods > 1.5 Ts (-1: not run)
    timer_max_ms: float = math.nan      # bare timer loop: longest period
    c_timer_late: int = -1              # the same loop in C (timer_floor.c; -1: not run)
    c_timer_max_ms: float = math.nan
    steal_ms: float = math.nan          # CPU time the hypervisor took from this VM meanwhile
    error: str = ''
    profile: str = ''

    @property
    def missed(self) -> int:
        return self.unanswered + self.late_answers + self.late_ticks


def analyse(records: Records, rate: float, window_start: int, window_end: int,
            result: RunResult) -> None:
    """Match commands to samples (see the module docstring) and fill ``result``."""
    period = 1e9 / rate
    states = [s for s in records.states if window_start <= s[0] <= window_end]
    if len(states) < 3:
        result.error = f'only {len(states)} joint_states in the window'
        return
    stamps = np.array([s[0] for s in states], dtype=np.int64)
    arrivals = np.array([s[2] for s in states], dtype=np.int64)
    index_of: dict[float, int] = {}
    for k, (_, y, _) in enumerate(states):
        index_of[y] = -1 if y in index_of else k        # -1: ambiguous (repeated value)
    command_times = np.array([c[0] for c in records.commands], dtype=np.int64)
    answer = np.full(len(states), -1, dtype=np.int64)
    for arrival, error, _ in records.diagnostics:
        k = index_of.get(-error, -2) if error != 0.0 else -2
        if k < 0 or command_times.size == 0:
            continue
        # The command is published just before its diagnostics, and the observer's executor
        # takes valve_command before controller_diagnostics: the last command to arrive at or
        # before the diagnostics (within a period) is the one.
        j = int(np.searchsorted(command_times, arrival, side='right')) - 1
        if j >= 0 and arrival - command_times[j] < period:
            answer[k] = command_times[j]
    tagged = answer >= 0
    # Fallback where the tag found nothing: the first command to arrive after the sample did
    # (at this observer) and before the next one.
    for k in np.flatnonzero(~tagged):
        j = int(np.searchsorted(command_times, arrivals[k]))
        limit = arrivals[k + 1] if k + 1 < len(states) else arrivals[k] + period
        if j < command_times.size and command_times[j] < limit:
            answer[k] = command_times[j]
    result.tagged = int(np.sum(tagged))
    ages = np.array([d[2] for d in records.diagnostics
                     if window_start <= d[0] <= window_end and d[2] >= 0.0])
    periods = np.diff(stamps)
    answered = answer[:-1] >= 0
    result.samples = len(states)
    result.window = (stamps[-1] - stamps[0]) * 1e-9
    result.achieved_rate = (len(states) - 1) / result.window
    result.latency = (answer - stamps)[answer >= 0]
    result.reader_latency = (answer - arrivals)[answer >= 0]
    result.unanswered = int(np.sum(~answered))
    result.late_answers = int(np.sum(answer[:-1][answered] > stamps[1:][answered]))
    result.late_ticks = int(np.sum(periods > 1.5 * period))
    result.max_period_ms = float(periods.max()) * 1e-6
    result.model_age_p99 = float(np.percentile(ages, 99)) * rate if ages.size else math.nan
    pings = np.array([arrival - sent * 1e9 for arrival, sent in records.pings
                      if window_start <= arrival <= window_end])
    result.ping = pings


def write_params(folder: Path, rate: float, law: str) -> dict[str, list[Path] | dict]:
    """Model file and per-node parameter overrides for a loop at ``rate`` Hz."""
    from pam_identify.model_file import save_model

    ts = 1.0 / rate
    model = fit_model(ts)
    model_path = folder / 'model.yaml'
    save_model(model_path, model, comment=f'bench_cross_process: LS ARX(2,2) at Ts = {ts} s')
    params = REPO_ROOT / 'params'
    return {
        'model': model,
        'estimator': ([params / 'mrls_estimator.yaml', model_path], {}),
        'controller': ([params / 'mvc_controller.yaml', model_path],
                       {'law': law, 'pid.sample_time': ts}),
        'trajectory': ([params / 'trajectory_generator.yaml'],
                       {'sample_time': ts, 'mode': 'step', 'offset': 0.0, 'step_height': 0.0,
                        'preview_decimation': PREVIEW_DECIMATION}),
    }


def wait_until(predicate, timeout: float, processes: list[ManagedProcess]) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        dead = [p for p in processes if not p.alive()]
        if dead:
            return False
        time.sleep(0.05)
    return predicate()


def run_rate(rate: float, seconds: float, law: str, folder: Path,
             transport_env: dict[str, str], profile: bool = False,
             priority: int = 0) -> RunResult:
    """
    One run of the four processes at ``rate`` Hz, measured over ``seconds``.

    ``priority`` > 0: ``realtime_priority`` of the observer (the instrument), of mvc_controller
    one above and of joint_sim (whose timer is the loop's clock) two above: the critical path
    preempts everything else, and a controller and an observer busy on both cores cannot delay
    a tick.
    """
    result = RunResult(rate)
    folder.mkdir(parents=True, exist_ok=True)
    setup = write_params(folder, rate, law)
    # A domain no participant uses, chosen right before ours bind their ports: other sessions
    # on this machine start ROS processes too, and participants of theirs in our domain take
    # the low participant ids, beyond which loopback discovery (initial peers) does not reach.
    domain_id = allocate_domain_id()
    print(f'   domain {domain_id}', flush=True)
    ts = 1.0 / rate
    bench = str(Path(__file__).resolve())
    records_path = folder / 'observer.npz'
    with ProcessHarness(folder, domain_id=domain_id) as harness:
        started: dict[str, ManagedProcess] = {}
        # The observer is a process like the nodes, started first: an observer on a thread of
        # this process saw late joiners only after 20-120 s (or never) on this shared machine.
        observer = harness.start('python', bench, '--observer', str(records_path),
                                 '--realtime-priority', str(priority),
                                 extra_env=transport_env)
        if not observer.wait_for_output('bench observer up', 60.0):
            result.error = 'observer did not start:\n' + harness.outputs()
            return result
        for name, script in (('estimator', 'mrls_estimator'), ('controller', 'mvc_controller'),
                             ('trajectory', 'trajectory_generator')):
            files, overrides = setup[name]
            if name == 'controller':
                overrides = {**overrides, 'realtime_priority': priority + 1 if priority else 0}
            started[name] = harness.start(script, params_files=files, params=overrides,
                                          extra_env=transport_env)
        # Both run until SIGINT: discovery time is not known in advance.
        started['joint_sim'] = harness.start('joint_sim', params={
            'mode': 'realtime', 'plant': 'pam', 'pam.sample_time': ts,
            'pam.integration_steps': integration_steps(ts),
            'realtime_priority': priority + 2 if priority else 0},
            extra_env=transport_env)
        started['ping'] = harness.start('python', bench, '--ping-publisher', str(3600.0),
                                        extra_env=transport_env)
        ready = observer.wait_for_output(r'bench ready (\d+)', DISCOVERY_TIMEOUT)
        if not ready:
            result.error = (f'no valve_command, joint_states and ping at the observer after '
                            f'{DISCOVERY_TIMEOUT:g} s:\n' + harness.outputs() + stacks(started))
            return result
        window_start = int(ready.group(1)) + int(WARM_UP * 1e9)
        window_end = window_start + int(seconds * 1e9)
        time.sleep(max(0.0, window_start * 1e-9 - time.time()))
        pids = {name: p.pid for name, p in started.items()}
        pids['observer'] = observer.pid
        cpu_before = {name: cpu_seconds(pid) for name, pid in pids.items()}
        recorders = start_profiles(started, seconds, folder) if profile else {}
        time.sleep(max(0.0, window_end * 1e-9 - time.time()))
        cpu_after = {name: cpu_seconds(pid) for name, pid in pids.items()}
        for name in pids:
            if cpu_before[name] is not None and cpu_after[name] is not None:
                result.cpu[name] = 100.0 * (cpu_after[name] - cpu_before[name]) / seconds
        result.profile = summarise_profiles(recorders, folder)
        time.sleep(0.3)
        observer.stop(signal.SIGINT, timeout=30.0)
        sim = started['joint_sim']
        sim.stop(signal.SIGINT)
        for line in sim.output().splitlines():
            if 'stopped:' in line:     # counters since its start, warm-up included
                result.sim_counters = line.split('stopped: ', 1)[-1].strip()
    if not records_path.exists():
        result.error = 'the observer saved no records'
        return result
    analyse(load_records(records_path), rate, window_start, window_end, result)
    return result


def stacks(processes: dict[str, ManagedProcess]) -> str:
    """``py-spy dump`` of every live process (when py-spy is installed), for a stuck run."""
    py_spy = Path(sys.executable).parent / 'py-spy'
    if not py_spy.exists():
        return ''
    text = ''
    for name, process in processes.items():
        if process.alive():
            dump = subprocess.run([str(py_spy), 'dump', '--pid', str(process.pid)],
                                  capture_output=True, text=True, timeout=60)
            text += f'--- py-spy dump {name} ---\n{dump.stdout}{dump.stderr}\n'
    return text


def start_profiles(processes: dict[str, ManagedProcess], seconds: float,
                   folder: Path) -> dict[str, subprocess.Popen]:
    """``py-spy record`` (raw folded stacks, 200 Hz) of each node process for ``seconds``."""
    py_spy = Path(sys.executable).parent / 'py-spy'
    if not py_spy.exists():
        print('   --profile: py-spy is not installed (pip install py-spy)')
        return {}
    return {name: subprocess.Popen(
        [str(py_spy), 'record', '--pid', str(process.pid), '--duration', str(int(seconds)),
         '--rate', '200', '--format', 'raw', '--nonblocking',
         '--output', str(folder / f'profile_{name}.txt')],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for name, process in processes.items() if name not in ('ping',)}


def summarise_profiles(recorders: dict[str, subprocess.Popen], folder: Path,
                       top: int = 6) -> str:
    """Per process: the share of samples in which each function is on the stack (top few)."""
    text = ''
    for name, recorder in recorders.items():
        try:
            recorder.wait(timeout=60)
        except subprocess.TimeoutExpired:
            recorder.kill()
        path = folder / f'profile_{name}.txt'
        if not path.exists():
            continue
        inclusive: dict[str, int] = {}
        total = idle = 0
        for line in path.read_text().splitlines():
            stack, _, count_text = line.rpartition(' ')
            count = int(count_text)
            total += count
            frames = {frame.split(' (')[0] for frame in stack.split(';')}
            if any('wait_for_ready_callbacks' in f for f in frames):
                idle += count
                continue
            for frame in frames:
                inclusive[frame] = inclusive.get(frame, 0) + count
        busy = max(total - idle, 1)
        best = sorted(inclusive.items(), key=lambda item: -item[1])
        skip = ('<module>', 'main', 'spin', 'spin_once', '_spin_once_impl', 'handler',
                '__call__', 'await_or_execute', 'spin_until_future_complete',
                'spin_once_until_future_complete', '_execute')
        shown = [f'{frame} {100 * count / busy:.0f}%' for frame, count in best
                 if frame.split('.')[-1] not in skip and not frame.startswith('process ')]
        text += (f'   {name}: busy {100 * (total - idle) / max(total, 1):.0f}% of samples; '
                 'of the busy ones: ' + ', '.join(shown[:top]) + '\n')
    return text


def ms(value: float) -> str:
    return f'{value:7.3f}' if math.isfinite(value) else '    n/a'


def print_table(results: list[RunResult]) -> None:
    print('\nrate   window samples achieved | loop latency ms        | ping ms         | '
          'missed: none/late/tick max period | model age  CPU % of a core        | bare timer   | '
          'C timer      | steal')
    print('Hz     s      in win  Hz       | p50     p99     max    | p50     p99     | '
          '                      ms         | p99 [Ts]   sim est ctl traj obs | late max ms  | '
          'late max ms  | ms')
    for r in results:
        if r.error:
            print(f'{r.rate:<6.0f} FAILED: {r.error.splitlines()[0]}')
            continue
        cpu = ' '.join(f'{r.cpu.get(n, math.nan):3.0f}'
                       for n in ('joint_sim', 'estimator', 'controller', 'trajectory',
                                 'observer'))
        print(f'{r.rate:<6.0f} {r.window:6.1f} {r.samples:7d} {r.achieved_rate:8.1f} | '
              f'{ms(percentile_ms(r.latency, 50))} {ms(percentile_ms(r.latency, 99))} '
              f'{ms(r.latency.max() * 1e-6 if r.latency.size else math.nan)} | '
              f'{ms(percentile_ms(r.ping, 50))} {ms(percentile_ms(r.ping, 99))} | '
              f'{r.unanswered:6d}/{r.late_answers:4d}/{r.late_ticks:4d} {ms(r.max_period_ms)} | '
              f'{r.model_age_p99:8.1f}   {cpu} | '
              + (f'{r.timer_late:4d} {ms(r.timer_max_ms)}' if r.timer_late >= 0 else '   —')
              + ' | ' + (f'{r.c_timer_late:4d} {ms(r.c_timer_max_ms)}' if r.c_timer_late >= 0
                         else '   —') + f' | {r.steal_ms:7.0f}')


def timer_probe(rate: float, seconds: float, priority: int) -> int:
    """
    Subprocess mode: the machine's own timing floor, no ROS (the baseline of missed periods).

    A Python loop sleeping to absolute deadlines at ``rate`` Hz for ``seconds``, under
    SCHED_FIFO ``priority`` when > 0 (as joint_sim's timer): prints ``timer <late> <max ms>``,
    the periods longer than 1.5 Ts and the longest. What it misses, no node can hold.
    """
    if priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    period = 1.0 / rate
    ticks = []
    start = time.perf_counter()
    for k in range(1, int(round(seconds * rate)) + 1):
        deadline = start + k * period
        while (remaining := deadline - time.perf_counter()) > 0:
            time.sleep(remaining)
        ticks.append(time.perf_counter())
    periods = np.diff(ticks)
    print(f'timer {int(np.sum(periods > 1.5 * period))} {1e3 * periods.max():.3f}', flush=True)
    return 0


def run_timer_probe(rate: float, seconds: float, priority: int, result: RunResult) -> None:
    """Run :func:`timer_probe` in a subprocess and keep its figures in ``result``."""
    output = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), '--timer-probe', str(rate),
         str(seconds), str(priority)], capture_output=True, text=True, timeout=seconds + 60)
    fields = output.stdout.split()
    if output.returncode == 0 and len(fields) == 3 and fields[0] == 'timer':
        result.timer_late, result.timer_max_ms = int(fields[1]), float(fields[2])


def steal_ms() -> float:
    """CPU time [ms] the hypervisor has taken from this machine since boot (/proc/stat)."""
    try:
        fields = Path('/proc/stat').read_text().split('\n', 1)[0].split()
    except OSError:
        return math.nan
    return 1e3 * int(fields[8]) / os.sysconf('SC_CLK_TCK') if len(fields) > 8 else math.nan


def build_c_timer(folder: Path) -> Path | None:
    """Compile ``timer_floor.c`` into ``folder`` with the system's ``cc`` (None: no compiler)."""
    executable = folder / 'timer_floor'
    try:
        subprocess.run(['cc', '-O2', '-o', str(executable),
                        str(Path(__file__).with_name('timer_floor.c'))],
                       check=True, capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return executable


def run_c_timer(executable: Path, rate: float, seconds: float, priority: int,
                result: RunResult) -> None:
    """Run the C timer loop and keep its figures in ``result``."""
    output = subprocess.run([str(executable), f'{rate:g}', f'{seconds:g}', str(priority)],
                            capture_output=True, text=True, timeout=seconds + 60)
    fields = output.stdout.split()
    if output.returncode == 0 and len(fields) == 3 and fields[0] == 'c_timer':
        result.c_timer_late, result.c_timer_max_ms = int(fields[1]), float(fields[2])


def ping_publisher(seconds: float) -> int:
    """Subprocess mode: publish Float64(data = send time [s]) at 100 Hz for ``seconds``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import Float64

    from pam_sim.ros_common import RELIABLE_QOS, prepare_ros_environment

    prepare_ros_environment()
    rclpy.init()
    node = rclpy.create_node('bench_ping')
    publisher = node.create_publisher(Float64, PING_TOPIC, RELIABLE_QOS)
    end = time.monotonic() + seconds

    def tick() -> None:
        if publisher.get_subscription_count() > 0:
            publisher.publish(Float64(data=time.time()))
        if time.monotonic() > end:
            raise SystemExit(0)

    node.create_timer(1.0 / PING_RATE, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException, SystemExit):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the sweep and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0,
                        help='measured window per rate [s] (default 60: the goal\'s definition)')
    parser.add_argument('--quick', action='store_true', help='5 s per rate')
    parser.add_argument('--rates', default='100,250,500,750,1000',
                        help='comma-separated loop rates [Hz]; the first should be 100')
    parser.add_argument('--law', default='gpc', choices=('gpc', 'mvc', 'pid'))
    parser.add_argument('--transport', default='udp', choices=('udp', 'default'),
                        help='udp: FASTDDS_BUILTIN_TRANSPORTS=UDPv4, as the test harness asks; '
                             'default: Fast DDS\'s default. Under LOCALHOST discovery '
                             'rmw_fastrtps sets the transports itself, and shared memory was '
                             'in use with either here (segments in /dev/shm)')
    parser.add_argument('--profile', default='', metavar='RATES',
                        help='comma-separated rates at which py-spy samples every node process '
                             'over the window and the busiest functions are printed')
    parser.add_argument('--realtime-priority', type=int, default=0, metavar='N',
                        help='SCHED_FIFO priority N of the observer, N + 1 of mvc_controller, '
                             'N + 2 of joint_sim (their realtime_priority parameter; 0: default '
                             'scheduling)')
    parser.add_argument('--no-timer-baseline', action='store_true',
                        help='skip the bare timer loop run before each rate (the machine\'s own '
                             'missed periods at that rate over the same window)')
    parser.add_argument('--observer', metavar='NPZ', help=argparse.SUPPRESS)
    parser.add_argument('--timer-probe', nargs=3, metavar=('RATE', 'SECONDS', 'PRIORITY'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--ping-publisher', type=float, metavar='SECONDS',
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.ping_publisher is not None:
        return ping_publisher(args.ping_publisher)
    if args.timer_probe is not None:
        rate, seconds, priority = args.timer_probe
        return timer_probe(float(rate), float(seconds), int(priority))
    if args.observer is not None:
        return observer_process(Path(args.observer), args.realtime_priority)
    seconds = 5.0 if args.quick else args.seconds
    rates = [float(r) for r in args.rates.split(',')]
    profile_rates = {float(r) for r in args.profile.split(',') if r}
    transport = 'UDPv4' if args.transport == 'udp' else 'DEFAULT'
    folder = Path(tempfile.mkdtemp(prefix='pam_bench_xproc_'))
    os.environ.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                       'ROS_LOG_DIR': str(folder / 'ros_log'),
                       'FASTDDS_BUILTIN_TRANSPORTS': transport})
    if 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ:
        (folder / 'fastdds_profile.xml').write_text(LEASE_PROFILE)
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(folder / 'fastdds_profile.xml')
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    print(f'bench_cross_process: rates {rates} Hz, {seconds:g} s each, law {args.law}, '
          f'transport {transport}, realtime priority {args.realtime_priority}, Fast DDS profile '
          f'{os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]}, logs in {folder}, '
          f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    c_timer = None if args.no_timer_baseline else build_c_timer(folder)
    results: list[RunResult] = []
    for rate in rates:
        print(f'-- {rate:g} Hz ...', flush=True)
        result = run_rate(rate, seconds, args.law, folder / f'rate_{rate:g}',
                          {'FASTDDS_BUILTIN_TRANSPORTS': transport},
                          profile=rate in profile_rates, priority=args.realtime_priority)
        if not args.no_timer_baseline:
            timer_priority = args.realtime_priority + 2 if args.realtime_priority else 0
            steal_before = steal_ms()
            run_timer_probe(rate, seconds, timer_priority, result)
            if c_timer is not None:
                run_c_timer(c_timer, rate, seconds, timer_priority, result)
            result.steal_ms = steal_ms() - steal_before
        results.append(result)
        if result.error:
            print(result.error)
        else:
            print(f'   {result.samples} samples ({result.tagged} matched by the tag, the '
                  f'rest by arrival order), missed {result.missed} '
                  f'(unanswered {result.unanswered}, late {result.late_answers}, '
                  f'late ticks {result.late_ticks}); joint_sim: {result.sim_counters}')
            if result.window < 0.9 * seconds:
                print(f'   NOTE: the window is {result.window:.1f} s of {seconds:g} s: the '
                      'streams stopped reaching the observer (a DDS stall; see the logs in the '
                      'rate folder)')
            print(result.profile, end='')
    print_table(results)
    print('\nloop latency: arrival of valve_command at this observer minus the joint_states '
          'header stamp (joint_sim\'s system clock, taken right before publishing), matched by '
          'the tag error = -position in controller_diagnostics; ping: one-way Float64 from '
          'another process at 100 Hz in the same run. missed = unanswered samples / answers '
          'after the next sample / periods > 1.5 Ts. bare timer: a Python loop sleeping to '
          'absolute deadlines at the rate, no ROS, at joint_sim\'s priority, over the same '
          'window just before: periods > 1.5 Ts the machine itself misses; C timer: the same '
          'loop in C (bench/timer_floor.c, clock_nanosleep to absolute deadlines, memory '
          'locked); steal: CPU time the hypervisor took from this VM over those two loops.')
    held = [r.rate for r in results if not r.error and r.missed == 0]
    base = next((r for r in results if not r.error and r.rate == 100.0), None)
    if base is not None:
        print(f'100 Hz loop latency p50 {percentile_ms(base.latency, 50):.3f} ms, p99 '
              f'{percentile_ms(base.latency, 99):.3f} ms (goal p99 <= 2 ms) beside ping p50 '
              f'{percentile_ms(base.ping, 50):.3f} ms, p99 {percentile_ms(base.ping, 99):.3f} ms')
    verdict = f'{max(held):g} Hz' if held else 'none of the rates'
    print(f'highest rate with no missed period over {seconds:g} s: {verdict} '
          '(goal >= 500 Hz over 60 s)')
    floor = [r.rate for r in results if r.timer_late > 0]
    if floor:
        print(f'the bare timer loop itself missed periods at {", ".join(f"{r:g}" for r in floor)}'
              ' Hz: no process can hold those rates on this machine')
    c_floor = [r.rate for r in results if r.c_timer_late > 0]
    if c_floor:
        print(f'so did the C timer loop at {", ".join(f"{r:g}" for r in c_floor)} Hz: the '
              'floor is the machine (the hypervisor\'s scheduling), not Python or ROS')
    return 0


if __name__ == '__main__':
    sys.exit(main())
