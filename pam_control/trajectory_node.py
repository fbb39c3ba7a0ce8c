"""The ``trajectory_generator`` node: reference and its preview, or open-loop PRBS excitation."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pam_control.estimator_node import JointStateFilter
from pam_control.trajectory import (PrbsExcitation, TrajectoryConfig, TrajectoryError,
                                    check_config, make_trajectory)
from pam_sim.cdr import SerializedTemplate
from pam_sim.diagnostics import NodeStatus
from pam_sim.parameters import ConfigError, spec
from pam_sim.ros_common import (PUBLISHER_QOS, SENSOR_QOS, Topics, declare_config,
                                quiet_after_shutdown, run_node)

__all__ = ['GeneratorConfig', 'TrajectoryGeneratorNode', 'main']

# At most this many late samples are published when the clock jumped (a paused run resuming).
_CATCH_UP = 10


@dataclass(frozen=True)
class GeneratorConfig:
    """Timing and naming of the generator (the shape lives in :class:`TrajectoryConfig`)."""

    joint_name: str = field(default='pam_joint', metadata=spec(
        '', 'joint name in reference and preview messages'))
    frame_id: str = field(default='pam_joint_link', metadata=spec(
        '', 'frame id of the reference messages'))
    sample_time: float = field(default=0.01, metadata=spec(
        's', 'publishing period Ts of reference and preview (preview spacing)', 1e-4, 1.0))
    preview_horizon: int = field(default=50, metadata=spec(
        'samples', 'H: the preview holds r(t0 + i Ts), i = 0..H', 0, 1000))
    preview_decimation: int = field(default=1, metadata=spec(
        'periods', 'publish the preview every n-th period (1: every Ts); a consumer indexing '
        'it by time sees the same reference while H - n + 1 covers its horizon', 1, 1000))


class TrajectoryGeneratorNode(Node):
    """
    Publish ``reference`` + ``reference_preview`` every Ts, or PRBS on ``valve_command``.

    Modes ``ladder``, ``sine``, ``step``, ``waypoints``: a timer on the node clock (simulation
    time under ``use_sim_time``) publishes, for ``t0 = now()``, ``reference`` (JointState with
    ``r(t0)``, ``ṙ(t0)``, stamped ``t0``) and ``reference_preview`` (JointTrajectory stamped
    ``t0`` with points ``r(t0 + i·Ts)``, i = 0..H). The trajectory's time is the simulation
    time under ``use_sim_time`` (the simulation starts at 0), else the time since the node's
    first sample: the ladder's first step comes 5 s after the start, not at the Unix epoch.
    Mode ``prbs``: for every usable ``joint_states`` sample stamped ``t_k`` it publishes
    ``valve_command = u_prbs(t_k)``, the voltage to hold over ``[t_k, t_k+1)`` — open loop,
    one command per sample, so a lockstep simulator advances and the run is deterministic for
    a seed. Usable: a finite position of ``joint_name``, stamped after the last usable sample
    (:class:`~pam_control.estimator_node.JointStateFilter`, as the estimator and the
    controller read it); any other message is answered with nothing, counted in
    :attr:`dropped_states` and warned about (throttled). Shape parameters may be changed at
    run time; an inconsistent set is refused with a reason.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('trajectory_generator', **kwargs)
        self.generator = declare_config(self, GeneratorConfig())
        self._shape = declare_config(self, TrajectoryConfig())
        check_config(self._shape)
        self._build()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.reference_publisher = self.create_publisher(
            JointState, Topics.REFERENCE, PUBLISHER_QOS)
        self.preview_publisher = self.create_publisher(
            JointTrajectory, Topics.REFERENCE_PREVIEW, PUBLISHER_QOS)
        self.valve_publisher = None
        self._joint: JointStateFilter | None = None
        # Both messages are serialised once and published as bytes with their stamp and values
        # rewritten (hot path: converting the 51-point preview from Python costs ~145 µs).
        ts_ns = round(self.generator.sample_time * 1e9)
        points = self.generator.preview_horizon + 1
        positions = SerializedTemplate.sentinels(points, 0)
        velocities = SerializedTemplate.sentinels(points, 1)
        reference = JointState(name=[self.generator.joint_name], position=positions[:1],
                               velocity=velocities[:1])
        reference.header.frame_id = self.generator.frame_id
        self._reference = SerializedTemplate(
            reference, {'position': positions[:1], 'velocity': velocities[:1]})
        preview = JointTrajectory(joint_names=[self.generator.joint_name], points=[
            JointTrajectoryPoint(positions=[position], velocities=[velocity],
                                 time_from_start=Duration(sec=(i * ts_ns) // 1_000_000_000,
                                                          nanosec=(i * ts_ns) % 1_000_000_000))
            for i, (position, velocity) in enumerate(zip(positions, velocities))])
        preview.header.frame_id = self.generator.frame_id
        self._preview = SerializedTemplate(
            preview, {'position': positions, 'velocity': velocities})
        self._ts_ns = ts_ns
        # The trajectory is sampled in blocks covering a preview and the references until the
        # next one: each value is the same function of its own time, computed once.
        self._block_offsets = np.arange(max(points, self.generator.preview_decimation))
        self._block: tuple[int, np.ndarray, np.ndarray] | None = None
        self._last_sample: int | None = None
        #: node time [ns] at which the trajectory's t = 0 lies (None: not started yet)
        self._origin_ns: int | None = 0 if self.get_parameter('use_sim_time').value else None
        self._timer = self.create_timer(self.generator.sample_time, self._on_timer)
        self._open_loop_io()
        self.get_logger().info(
            f'mode {self._shape.mode}: '
            + ('PRBS on valve_command, one command per joint_states sample'
               if self._shape.mode == 'prbs' else
               f'reference + preview (H = {self.generator.preview_horizon}) every '
               f'{self.generator.sample_time} s'))

    @property
    def shape(self) -> TrajectoryConfig:
        """Return the trajectory configuration in force."""
        return self._shape

    @property
    def dropped_states(self) -> int:
        """Count the ``joint_states`` messages answered with no command (mode ``prbs``)."""
        return self._joint.dropped if self._joint is not None else 0

    @property
    def time_restarts(self) -> int:
        """Count the new runs seen in the ``joint_states`` stamps (they went back > 1 s)."""
        return self._joint.restarts if self._joint is not None else 0

    def _build(self) -> None:
        self.trajectory = make_trajectory(self._shape)
        self.excitation = PrbsExcitation(self._shape)
        self._block = None

    def _open_loop_io(self) -> None:
        # Only in prbs mode: a valve_command publisher is what a lockstep joint_sim waits for,
        # and joint_states at 100 Hz is not worth deserialising otherwise.
        if self._shape.mode != 'prbs' or self.valve_publisher is not None:
            return
        self.valve_publisher = self.create_publisher(Float64, Topics.VALVE_COMMAND, PUBLISHER_QOS)
        self._command = SerializedTemplate.float64()
        self._joint = JointStateFilter(self.generator.joint_name)
        self.create_subscription(JointState, Topics.JOINT_STATES, self._on_joint_state,
                                 SENSOR_QOS, raw=True)

    diagnostic_task = 'reference trajectory'

    def diagnostic_status(self) -> NodeStatus:
        """Report the mode and the preview (pam_sim.diagnostics)."""
        mode = self._shape.mode
        return NodeStatus(message=f'mode {mode}', values={
            'mode': mode, 'sample_time_s': self.generator.sample_time,
            'preview_horizon': self.generator.preview_horizon,
            'dropped_states': self.dropped_states})

    @quiet_after_shutdown
    def _on_timer(self) -> None:
        # Publish once for every sample k = round(now / Ts) since the last call, in order: a
        # sim-time timer can fire with the clock not yet (or already twice) advanced, and each
        # reference must still appear once, stamped on the sample grid.
        if self._shape.mode == 'prbs':
            return
        sample = round(self.get_clock().now().nanoseconds / self._ts_ns)
        if self._origin_ns is None:
            self._origin_ns = sample * self._ts_ns
        last = self._last_sample
        first = sample if last is None or sample < last else max(last + 1, sample - _CATCH_UP)
        for k in range(first, sample + 1):
            self.publish_reference(k * self._ts_ns)
        self._last_sample = sample

    def publish_reference(self, stamp_ns: int) -> None:
        """Publish the reference at ``t0 = stamp_ns`` and, on every n-th sample, its preview."""
        sample = round(stamp_ns / self._ts_ns)
        with_preview = sample % self.generator.preview_decimation == 0
        block = self._block
        if with_preview or block is None or not 0 <= sample - block[0] < len(block[1]):
            # t_i = (k + i)·Ts from integer nanoseconds: each preview time is exactly the stamp
            # of its sample, so a step on the grid lands on the same sample in preview and
            # reference.
            times = ((sample + self._block_offsets) * self._ts_ns - (self._origin_ns or 0)) / 1e9
            block = self._block = (sample, *self.trajectory.sample(times))
        start, positions, velocities = block
        i = sample - start
        self.reference_publisher.publish(self._reference.fill(
            stamp_ns, position=positions[i], velocity=velocities[i]))
        if with_preview:
            points = self.generator.preview_horizon + 1
            self.preview_publisher.publish(self._preview.fill(
                stamp_ns, position=positions[:points], velocity=velocities[:points]))

    @quiet_after_shutdown
    def _on_joint_state(self, data: bytes) -> None:
        if self._shape.mode != 'prbs':
            return
        sample, reason = self._joint.accept_bytes(data)
        if sample is None:
            # Answering it would put an extra command into the excitation (and a lockstep
            # simulator's step): the one answer per sample is for the joint's own samples.
            self.get_logger().warning(
                f'dropped joint_states ({self._joint.dropped} so far): {reason}',
                throttle_duration_sec=5.0)
            return
        if sample.restarted:
            self.get_logger().warning(reason)
        self.valve_publisher.publish(self._command.fill(data=self.excitation.voltage(sample.time)))

    def _replaced(self, parameters: list[Parameter]) -> TrajectoryConfig:
        names = {f.name for f in dataclasses.fields(TrajectoryConfig)}
        changes = {p.name: (tuple(p.value) if isinstance(p.value, (list, tuple)) else p.value)
                   for p in parameters if p.name in names}
        return dataclasses.replace(self._shape, **changes)

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        generator_names = {f.name for f in dataclasses.fields(GeneratorConfig)}
        fixed = [p.name for p in parameters if p.name in generator_names]
        if fixed:
            return SetParametersResult(
                successful=False, reason=f'{", ".join(fixed)} can only be set at start')
        try:
            check_config(self._replaced(parameters))
        except (ConfigError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        self._shape = self._replaced(parameters)
        self._build()
        self._open_loop_io()


def main(args: list[str] | None = None) -> int:
    """Run the generator until SIGINT, SIGTERM or shutdown; exit 2 on a bad parameter."""
    return run_node('trajectory_generator', TrajectoryGeneratorNode, args,
                    startup_errors=(TrajectoryError, ConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main())
