"""The ``joint_sim`` node: the simulated PAM (or ARX) joint on ROS topics, realtime or lockstep."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Union

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64

from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.cdr import SerializedTemplate, read_float64
from pam_sim.diagnostics import NodeStatus
from pam_sim.disturbances import DisturbanceSchedule
from pam_sim.parameters import ConfigError, spec, validate
from pam_sim.plant import Measurement, PamJointParams, PamJointPlant
from pam_sim.ros_common import (PUBLISHER_QOS, RELIABLE_QOS, Topics, declare_array, declare_config,
                                quiet_after_shutdown, refuse_invalid, run_node, spin_events)

__all__ = ['JointSimSettings', 'JointSimNode', 'DISTURBANCE_ARRAYS', 'main']

Plant = Union[PamJointPlant, ArxPlant]
PAM_PREFIX = 'pam.'
ARX_PREFIX = 'arx.'
DISTURBANCE_PREFIX = 'disturbance.'
#: s of wall time after which a lockstep run not yet started says, every as long, what it lacks.
START_WAIT_REPORT = 5.0
#: Disturbance schedule parameters given as arrays (DisturbanceSchedule.from_arrays), with types.
DISTURBANCE_ARRAYS = {
    'load_times': (Parameter.Type.DOUBLE_ARRAY, 's', 'start time of each load event'),
    'load_torques': (Parameter.Type.DOUBLE_ARRAY, 'N·m',
                     'final torque of each load event (positive pushes towards -θ)'),
    'load_durations': (Parameter.Type.DOUBLE_ARRAY, 's',
                       'how long each load acts (.inf: to the end; none given: all permanent)'),
    'load_ramps': (Parameter.Type.DOUBLE_ARRAY, 's',
                   'ramp time of each load from 0 (none given: all steps)'),
    'change_times': (Parameter.Type.DOUBLE_ARRAY, 's', 'time of each plant parameter change'),
    'change_names': (Parameter.Type.STRING_ARRAY, '',
                     'plant parameter each change sets (a field of the plant, e.g. inertia)'),
    'change_values': (Parameter.Type.DOUBLE_ARRAY, '', 'value each change sets (plant units)'),
}
#: Parameters that only take effect at start (run-time changes are refused with this reason).
FIXED_AT_START = ('plant', 'mode', 'seed', 'joint_name', 'frame_id', 'start_subscribers',
                  'start_publishers', 'start_recorders', 'start_settle')


@dataclass(frozen=True)
class JointSimSettings:
    """Node-level settings of ``joint_sim`` (the plant's own constants are its params)."""

    plant: str = field(default='pam', metadata=spec(
        '', 'plant model: the physical PAM joint or a linear ARX plant of known truth',
        choices=('pam', 'arx')))
    mode: str = field(default='realtime', metadata=spec(
        '', 'realtime: a wall-clock timer steps every Ts; lockstep: one step per valve_command '
        'after each published state, /clock published', choices=('realtime', 'lockstep')))
    seed: int = field(default=0, metadata=spec(
        '', 'seed of the measurement noise (same seed, same commands: same run)', 0, 2**31 - 1))
    command_timeout: float = field(default=0.2, metadata=spec(
        's', 'no valid valve_command for this long (simulated time) puts the valve to its '
        'closed centre (5 V)', 0.0, 3600.0, exclusive_minimum=True))
    lockstep_timeout: float = field(default=1.0, metadata=spec(
        's', 'lockstep: wall-clock wait for a valve_command before stepping with the last '
        'command held', 0.0, 3600.0, exclusive_minimum=True))
    start_subscribers: int = field(default=1, metadata=spec(
        '', 'lockstep: joint_states subscribers to wait for before the first state', 0, 1000))
    start_publishers: int = field(default=1, metadata=spec(
        '', 'lockstep: valve_command publishers to wait for before the first state', 0, 1000))
    start_recorders: int = field(default=0, metadata=spec(
        '', 'lockstep: bag recorders to wait for before the first state: every topic joint_sim '
        'publishes (valve_applied, muscle_pressure/*, load_torque, ground_truth/joint_states, '
        '/clock) has this many subscribers matched, and valve_command this many besides '
        'joint_sim, so a recording has every message from t = 0', 0, 1000))
    start_settle: float = field(default=0.2, metadata=spec(
        's', 'lockstep: wall-clock time the start condition must hold before the first state '
        '(a peer in another process may see the match a little after joint_sim does, and miss '
        'sample 0; 0 in one process)', 0.0, 60.0))
    duration: float = field(default=0.0, metadata=spec(
        's', 'simulated time after which the node stops stepping and reports finished '
        '(0: run until shut down)', 0.0, 1e7))
    joint_name: str = field(default='pam_joint', metadata=spec(
        '', 'JointState.name[0] of the simulated joint'))
    frame_id: str = field(default='pam_joint_link', metadata=spec(
        '', 'header.frame_id of every stamped message'))
    auxiliary_decimation: int = field(default=1, metadata=spec(
        'samples', 'publish muscle_pressure/*, load_torque and ground_truth/joint_states on '
        'every n-th sample only (1: every Ts; they are ground truth for reports, no node of the '
        'loop reads them)', 1, 1000))

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class _Configuration:
    """Everything read from the parameters: enough to build the plant and run the node."""

    settings: JointSimSettings
    pam: PamJointParams
    arx: ArxPlantParams
    schedule: DisturbanceSchedule

    @property
    def sample_time(self) -> float:
        return (self.pam if self.settings.plant == 'pam' else self.arx).sample_time

    def valve_limits(self) -> tuple[float, float, float]:
        """``(minimum, centre, maximum)`` valve voltage of the selected plant [V]."""
        if self.settings.plant == 'pam':
            centre, half = self.pam.valve_centre_voltage, self.pam.valve_half_range
            return centre - half, centre, centre + half
        return self.arx.voltage_min, self.arx.input_offset, self.arx.voltage_max

    def build_plant(self) -> Plant:
        if self.settings.plant == 'pam':
            return PamJointPlant(self.pam, self.schedule, seed=self.settings.seed)
        return ArxPlant(self.arx, self.schedule, seed=self.settings.seed)


def _replace(config: Any, prefix: str, values: dict[str, Any]) -> Any:
    """``config`` with the parameters ``prefix + field`` found in ``values`` replacing fields."""
    changes = {}
    for item in dataclasses.fields(config):
        name = prefix + item.name
        if name in values:
            value = values[name]
            changes[item.name] = tuple(value) if isinstance(
                getattr(config, item.name), tuple) else value
    return dataclasses.replace(config, **changes) if changes else config


class JointSimNode(Node):
    """
    Simulate the joint and publish it as in msg_conventions.md ("Topics", "Timing").

    Attributes
    ----------
    counters : dict[str, int]
        ``steps``, ``commands``, ``nonfinite`` (NaN/inf commands ignored), ``saturated``
        (commands clipped to the valve range), ``watchdog`` (times the command timeout put the
        valve to its centre), ``lockstep_timeouts`` (steps taken without a command),
        ``late_ticks`` (realtime: timer ticks more than 1.5 periods after the previous one),
        ``rebuilds`` (plant rebuilt by a run-time parameter change).
    finished : bool
        True once ``duration`` of simulated time has been run; ``finished_future`` completes
        then too (``rclpy.spin_until_future_complete``).
    measurement : Measurement
        The last published sample.
    applied_voltage : float
        The voltage held over the current period [V].

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('joint_sim', **kwargs)
        settings = declare_config(self, JointSimSettings())
        pam = declare_config(self, PamJointParams(), PAM_PREFIX)
        arx = declare_config(self, ArxPlantParams(), ARX_PREFIX)
        self._disturbance_values = self._declare_disturbances()
        self._config = _Configuration(settings, pam, arx,
                                      self._schedule_from(self._disturbance_values))
        self._plant = self._config.build_plant()
        self._checks = [refuse_invalid(JointSimSettings),
                        refuse_invalid(PamJointParams, PAM_PREFIX),
                        refuse_invalid(ArxPlantParams, ARX_PREFIX)]
        self._candidate: _Configuration | None = None
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.counters = {name: 0 for name in (
            'steps', 'commands', 'nonfinite', 'saturated', 'watchdog', 'lockstep_timeouts',
            'late_ticks', 'rebuilds')}
        self.finished = False
        self.finished_future = Future()
        self._lockstep = settings.mode == 'lockstep'
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        # The simulator is the clock source in lockstep, and in realtime under use_sim_time (as
        # a physics simulator is): stamps are then the simulated time it publishes on /clock.
        self._publish_clock = self._lockstep or use_sim_time
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._base_ns = 0                  # simulated time at the last plant (re)build
        self._plant_steps = 0              # steps since then
        self._sim_ns = 0                   # simulated time now
        self._last_command_ns = 0          # simulated time of the last finite command
        self._watchdog_active = False
        self._commands_in_period = 0
        self._started = False
        self._ready_since: float | None = None   # monotonic [s] the start condition holds from
        self._created = time.monotonic()
        self._awaiting = False
        self._awaiting_since = 0.0
        self._timer = None
        self._last_tick = 0.0

        self._state_pub = self.create_publisher(JointState, Topics.JOINT_STATES, PUBLISHER_QOS)
        self._applied_pub = self.create_publisher(Float64, Topics.VALVE_APPLIED, PUBLISHER_QOS)
        self._agonist_pub = self.create_publisher(
            FluidPressure, Topics.PRESSURE_AGONIST, PUBLISHER_QOS)
        self._antagonist_pub = self.create_publisher(
            FluidPressure, Topics.PRESSURE_ANTAGONIST, PUBLISHER_QOS)
        self._load_pub = self.create_publisher(Float64, Topics.LOAD_TORQUE, PUBLISHER_QOS)
        self._truth_pub = self.create_publisher(JointState, Topics.GROUND_TRUTH, PUBLISHER_QOS)
        self._clock_pub = self.create_publisher(ClockMsg, Topics.CLOCK, PUBLISHER_QOS) \
            if self._publish_clock else None
        self._recorded_publishers = [self._applied_pub, self._agonist_pub,
                                     self._antagonist_pub, self._load_pub,
                                     self._truth_pub] + (
            [self._clock_pub] if self._clock_pub is not None else [])
        # valve_command as CDR bytes, read by pam_sim.cdr's reader (cheaper than a message)
        self._command_sub = self.create_subscription(
            Float64, Topics.VALVE_COMMAND, self._on_command, RELIABLE_QOS, raw=True)

        # Every message serialised once (hot path): each publish writes the stamp and values
        # into the bytes (SerializedTemplate), the message an ordinary publish would send.
        slots = SerializedTemplate.sentinels(3)
        state = JointState(name=[settings.joint_name], position=slots[:1], velocity=slots[1:2],
                           effort=slots[2:])
        state.header.frame_id = settings.frame_id
        self._state_template = SerializedTemplate(
            state, {'position': slots[:1], 'velocity': slots[1:2], 'effort': slots[2:]})
        self._clock_template = SerializedTemplate(ClockMsg(), {})
        pressure = FluidPressure(fluid_pressure=slots[0], variance=0.0)
        pressure.header.frame_id = settings.frame_id
        self._pressure_template = SerializedTemplate(pressure, {'pressure': slots[:1]})
        self._float64_template = SerializedTemplate.float64()

        low, self._safe_voltage, high = self._config.valve_limits()
        self._valve_range = (low, high)
        self.applied_voltage = self._safe_voltage
        self.measurement: Measurement = self._plant.reset()
        if self._lockstep:
            self._poll = self.create_timer(min(0.01, settings.lockstep_timeout / 2.0),
                                           self._on_poll, clock=self._wall)
            self.get_logger().info(
                f'lockstep, plant {settings.plant}, Ts {self._config.sample_time} s, seed '
                f'{settings.seed}: waiting for {settings.start_subscribers} joint_states '
                f'subscriber(s) and {settings.start_publishers} valve_command publisher(s)'
                + (f', {settings.start_recorders} recorder(s) of every topic'
                   if settings.start_recorders else ''))
        else:
            self.get_logger().info(
                f'realtime, plant {settings.plant}, Ts {self._config.sample_time} s, seed '
                f'{settings.seed}' + (', publishing /clock' if self._publish_clock else ''))
            self._start()

    # -- parameters ------------------------------------------------------------------------
    def _declare_disturbances(self) -> dict[str, Any]:
        values: dict[str, Any] = {}
        for name, (kind, unit, text) in DISTURBANCE_ARRAYS.items():
            full = DISTURBANCE_PREFIX + name
            descriptor = ParameterDescriptor(
                name=full, description=text + (f' [{unit}]' if unit else '')
                + ' (leave out for none)')
            values[full] = declare_array(self, full, kind, descriptor)
        full = DISTURBANCE_PREFIX + 'permanent_load'
        values[full] = self.declare_parameter(full, 0.0, ParameterDescriptor(
            name=full, description='extra load torque present from t = 0 [N·m]')).value
        return values

    @staticmethod
    def _schedule_from(values: dict[str, Any]) -> DisturbanceSchedule:
        arrays = {name: list(values.get(DISTURBANCE_PREFIX + name) or [])
                  for name in DISTURBANCE_ARRAYS}
        return DisturbanceSchedule.from_arrays(
            permanent_load=float(values[DISTURBANCE_PREFIX + 'permanent_load']), **arrays)

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        fixed = [p.name for p in parameters if p.name in FIXED_AT_START]
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(fixed)} can only be set at start (restart joint_sim)'))
        for check in self._checks:
            result = check(parameters)
            if not result.successful:
                return result
        values = {p.name: p.value for p in parameters}
        try:
            candidate = self._configuration_with(values)
            if candidate.pam != self._config.pam or candidate.arx != self._config.arx \
                    or candidate.schedule != self._config.schedule:
                candidate.build_plant()       # the plant checks the scheduled changes' names
        except Exception as error:  # noqa: BLE001 - a parameter service must answer, not die
            return SetParametersResult(successful=False, reason=str(error))
        self._candidate = candidate
        return SetParametersResult(successful=True)

    def _configuration_with(self, values: dict[str, Any]) -> _Configuration:
        config = self._config
        schedule = config.schedule
        disturbances = {k: v for k, v in values.items() if k in self._disturbance_values}
        if disturbances:
            schedule = self._schedule_from({**self._disturbance_values, **disturbances})
        return _Configuration(_replace(config.settings, '', values),
                              _replace(config.pam, PAM_PREFIX, values),
                              _replace(config.arx, ARX_PREFIX, values), schedule)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        candidate, self._candidate = self._candidate, None
        if candidate is None or candidate == self._config:
            return
        old, self._config = self._config, candidate
        self._disturbance_values.update(
            {p.name: p.value for p in parameters if p.name in self._disturbance_values})
        if (candidate.pam, candidate.arx, candidate.schedule) != (old.pam, old.arx, old.schedule):
            self._rebuild(old.sample_time)
        if self._lockstep and candidate.settings.lockstep_timeout != \
                old.settings.lockstep_timeout:
            self._poll.cancel()
            self._poll = self.create_timer(min(0.01, candidate.settings.lockstep_timeout / 2.0),
                                           self._on_poll, clock=self._wall)
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{p.name}={p.value}' for p in parameters))

    def _rebuild(self, old_sample_time: float) -> None:
        """Rebuild the plant from the new parameters; simulated time goes on from now."""
        self._plant = self._config.build_plant()
        self._base_ns = self._sim_ns
        self._plant_steps = 0
        self.counters['rebuilds'] += 1
        low, self._safe_voltage, high = self._config.valve_limits()
        self._valve_range = (low, high)
        self.measurement = self._plant.reset()
        self.get_logger().warning(
            'plant parameters changed: plant rebuilt at rest at its centre equilibrium, its '
            'schedule counts from now, time stamps go on')
        if self._timer is not None and self._config.sample_time != old_sample_time:
            self._timer.cancel()
            self._timer = self.create_timer(self._config.sample_time, self._on_tick,
                                            clock=self._wall)

    @property
    def settings(self) -> JointSimSettings:
        """Return the node settings in force."""
        return self._config.settings

    @property
    def plant(self) -> Plant:
        """Return the plant being simulated (rebuilt when a plant parameter changes)."""
        return self._plant

    # -- time ------------------------------------------------------------------------------
    def _stamp_ns(self) -> int:
        if self._publish_clock:
            return self._sim_ns
        return self.get_clock().now().nanoseconds

    def _advance_time(self) -> None:
        self._plant_steps += 1
        self._sim_ns = self._base_ns + round(self._plant_steps * self._config.sample_time * 1e9)

    # -- the loop --------------------------------------------------------------------------
    def _start(self) -> None:
        self._started = True
        self._publish_state()
        if self._lockstep:
            self._await_command()
        else:
            self._publish_applied()
            self._last_tick = time.monotonic()
            self._timer = self.create_timer(self._config.sample_time, self._on_tick,
                                            clock=self._wall)

    def _missing_peers(self) -> list[str]:
        """Return what the lockstep start condition lacks (``/load_torque 0/1 recorder(s)``)."""
        settings = self._config.settings
        missing = []
        subscribers = self._state_pub.get_subscription_count()
        if subscribers < settings.start_subscribers:
            missing.append(f'{self._state_pub.topic_name} {subscribers}/'
                           f'{settings.start_subscribers} subscriber(s)')
        publishers = self._command_sub.get_publisher_count()
        if publishers < settings.start_publishers:
            missing.append(f'{self._command_sub.topic_name} {publishers}/'
                           f'{settings.start_publishers} publisher(s)')
        recorders = settings.start_recorders
        if not recorders:
            return missing
        # A recorder subscribes each topic once it discovers its publisher: each must be
        # matched, or the first messages of the later ones are lost (their publisher drops
        # what no reader is matched to; pressures and load_torque are not even published).
        for publisher in self._recorded_publishers:
            matched = publisher.get_subscription_count()
            if matched < recorders:
                missing.append(f'{publisher.topic_name} {matched}/{recorders} recorder(s)')
        others = self.count_subscribers(self._command_sub.topic_name) - 1
        if others < recorders:
            missing.append(f'{self._command_sub.topic_name} {others}/{recorders} recorder(s)')
        return missing

    def _await_command(self) -> None:
        self._awaiting = True
        self._awaiting_since = time.monotonic()

    @quiet_after_shutdown
    def _on_poll(self) -> None:
        """Lockstep: start once the peers are there; step on ``lockstep_timeout``."""
        if self.finished:
            return
        if not self._started:
            missing = self._missing_peers()
            if missing:
                self._ready_since = None
                if time.monotonic() - self._created >= START_WAIT_REPORT:
                    self.get_logger().info('still waiting to start: ' + ', '.join(missing),
                                           throttle_duration_sec=START_WAIT_REPORT)
            elif self._ready_since is None:
                self._ready_since = time.monotonic()
            if self._ready_since is not None and \
                    time.monotonic() - self._ready_since >= self._config.settings.start_settle:
                self._start()
            return
        if self._awaiting and \
                time.monotonic() - self._awaiting_since >= self._config.settings.lockstep_timeout:
            self.counters['lockstep_timeouts'] += 1
            self.get_logger().warning(
                f'no valve_command within lockstep_timeout '
                f'{self._config.settings.lockstep_timeout} s: holding '
                f'{self.applied_voltage:.3f} V', throttle_duration_sec=5.0)
            self._lockstep_step()

    def _lockstep_step(self) -> None:
        self._awaiting = False
        self._check_watchdog()
        self._publish_applied()
        self._step_plant()
        if not self.finished:
            self._await_command()

    @quiet_after_shutdown
    def _on_tick(self) -> None:
        """Realtime: integrate the period that just ended, publish, choose the next voltage."""
        if self.finished:
            return
        self._step_plant()
        if self.finished:
            return
        now = time.monotonic()
        if now - self._last_tick > 1.5 * self._config.sample_time:
            self.counters['late_ticks'] += 1
        self._last_tick = now
        tripped = self._check_watchdog()
        if self._commands_in_period == 0 or tripped:
            self._publish_applied()
        self._commands_in_period = 0

    def _step_plant(self) -> None:
        self.measurement = self._plant.step(self.applied_voltage)
        self._advance_time()
        self.counters['steps'] += 1
        self._publish_state()
        duration = self._config.settings.duration
        if duration > 0.0 and self._sim_ns >= round(duration * 1e9) - 1000:
            self._finish()

    def _finish(self) -> None:
        self.finished = True
        self._awaiting = False
        if self._timer is not None:
            self._timer.cancel()
        if not self.finished_future.done():
            self.finished_future.set_result(self.counters['steps'])
        self.get_logger().info(f'finished after {self._sim_ns / 1e9:.3f} s simulated: '
                               + self.counters_line())

    diagnostic_task = 'simulated PAM joint'

    def diagnostic_status(self) -> NodeStatus:
        """Report the mode, simulated time, valve and counters (pam_sim.diagnostics)."""
        settings = self._config.settings
        if self.finished:
            message = f'finished after {self._sim_ns / 1e9:.2f} s simulated'
        elif not self._started:
            message = 'waiting to start: ' + (', '.join(self._missing_peers()) or 'settling')
        else:
            message = f'{settings.mode}, {self._sim_ns / 1e9:.2f} s simulated'
        counters = dict(self.counters)
        faults = {name: counters.pop(name) for name in (
            'watchdog', 'nonfinite', 'late_ticks', 'lockstep_timeouts')}
        return NodeStatus(
            message=message,
            values={'mode': settings.mode, 'plant': settings.plant,
                    'simulated_time_s': self._sim_ns / 1e9,
                    'applied_voltage_v': self.applied_voltage, **counters},
            faults=faults,
            warning=('no valve_command: the watchdog holds the valve at its centre'
                     if self._watchdog_active and self._started and not self.finished else ''))

    def counters_line(self) -> str:
        """Return the counters as one ``name=value`` line (logged at the end of a run)."""
        return ' '.join(f'{name}={value}' for name, value in self.counters.items())

    def _check_watchdog(self) -> bool:
        """Put the valve to its centre after ``command_timeout``; True when it trips now."""
        timeout_ns = round(self._config.settings.command_timeout * 1e9)
        if self._watchdog_active or self._sim_ns - self._last_command_ns < timeout_ns:
            return False
        self._watchdog_active = True
        self.counters['watchdog'] += 1
        self.applied_voltage = self._safe_voltage
        self.get_logger().warning(
            f'no valid valve_command for {self._config.settings.command_timeout} s: valve to '
            f'{self._safe_voltage} V (closed centre)', throttle_duration_sec=1.0)
        return True

    @quiet_after_shutdown
    def _on_command(self, data: bytes) -> None:
        self.counters['commands'] += 1
        try:
            value = read_float64(data)
            problem = f'non-finite valve_command {value!r}'
        except ValueError as error:
            value = math.nan            # counted and ignored as a non-finite command
            problem = f'unreadable valve_command ({error})'
        if not math.isfinite(value):
            self.counters['nonfinite'] += 1
            self.get_logger().warning(
                f'ignored {problem}: holding {self.applied_voltage:.3f} V',
                throttle_duration_sec=1.0)
        else:
            low, high = self._valve_range
            if not low <= value <= high:
                self.counters['saturated'] += 1
                self.get_logger().warning(
                    f'valve_command {value!r} V outside [{low}, {high}] V: saturated',
                    throttle_duration_sec=1.0)
                value = min(max(value, low), high)
            self.applied_voltage = value
            self._last_command_ns = self._sim_ns
            self._watchdog_active = False
        if self.finished or not self._started:
            return
        if self._lockstep:
            if self._awaiting:
                self._lockstep_step()
        else:
            self._commands_in_period += 1
            self._publish_applied()

    # -- messages --------------------------------------------------------------------------
    def _publish_applied(self) -> None:
        self._applied_pub.publish(self._float64_template.fill(data=self.applied_voltage))

    def _publish_state(self) -> None:
        m = self.measurement
        nanoseconds = self._stamp_ns()
        if self._clock_pub is not None:
            self._clock_pub.publish(self._clock_template.fill(nanoseconds))
        self._state_pub.publish(self._state_template.fill(
            nanoseconds, position=m.position, velocity=m.velocity, effort=m.effort))
        if self.counters['steps'] % self._config.settings.auxiliary_decimation:
            return
        # Ground truth nobody reads is not published: a publish costs ~15 us even unread, and a
        # subscriber that appears (a recorder) gets every sample from then on.
        for publisher, value in ((self._agonist_pub, m.pressure_agonist),
                                 (self._antagonist_pub, m.pressure_antagonist)):
            if publisher.get_subscription_count():
                publisher.publish(self._pressure_template.fill(nanoseconds, pressure=value))
        if self._load_pub.get_subscription_count():
            self._load_pub.publish(self._float64_template.fill(data=m.load_torque))
        if self._truth_pub.get_subscription_count():    # the plant's state, no encoder
            self._truth_pub.publish(self._state_template.fill(
                nanoseconds, position=m.true_position, velocity=m.true_velocity,
                effort=m.effort))

    def destroy_node(self) -> None:
        """Log the counters (also after a signal shut the context down), then destroy."""
        if not self.finished:
            line = 'stopped: ' + self.counters_line()
            if self.context.ok():
                self.get_logger().info(line)
            else:       # a log call would also try /rosout, and rcl would print that it failed
                print(f'[{self.get_name()}] {line}', file=sys.stderr, flush=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run ``joint_sim`` until shut down or ``duration``; exit 2 on an invalid parameter."""
    return run_node('joint_sim', JointSimNode, args,
                    startup_errors=(ConfigError, ValueError, TypeError),
                    spin=lambda node: spin_events(node, node.finished_future))


if __name__ == '__main__':
    sys.exit(main())
