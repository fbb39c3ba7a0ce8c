"""
The ``mvc_controller`` node: a self-tuning control law (MVC, GPC or PID) over topics.

A thin shell around the laws of :mod:`pam_control.laws`: once per ``joint_states`` sample it
takes the angle ``y(t_k)``, the reference over the horizon (from ``reference_preview``, indexed
by time) and the newest model (``arx_params`` from ``mrls_estimator``, or the fixed model file),
calls the law and publishes the valve voltage on ``valve_command`` and what it did on
``controller_diagnostics`` (msg_conventions.md "Timing", step 2).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from pam_control.estimator_node import (DEFAULT_INITIAL_MODEL, MAX_ABS_POSITION,
                                        JointStateFilter, LabelledPublisher, declare_model,
                                        labelled_values, model_from_labelled)
from pam_control.law_common import LAW_CODES, VALVE_CENTRE, VALVE_MAX, VALVE_MIN
from pam_control.laws import CONFIG_TYPES, LAW_NAMES, ControlLaw, make_law
from pam_identify.arx import ArxModel, ModelError
from pam_sim.cdr import (JointStateReader, JointTrajectoryData, JointTrajectoryReader,
                         LabelledArrayReader, SerializedTemplate)
from pam_sim.diagnostics import NodeStatus
from pam_sim.ros_common import (PUBLISHER_QOS, RELIABLE_QOS, SENSOR_QOS, Topics, declare_config,
                                quiet_after_shutdown, refuse_invalid, run_node)

__all__ = ['MvcControllerNode', 'ReferencePreview', 'main']


class ReferencePreview:
    """
    The newest known future reference, sampled by absolute time.

    ``times`` [s] strictly increasing, ``positions`` [rad]; a request beyond either end is held
    at the end value (and reported), so any preview that covers the horizon gives the same
    reference vector.
    """

    def __init__(self, times: np.ndarray, positions: np.ndarray) -> None:
        self.times = times
        self.positions = positions

    @classmethod
    def from_data(cls, message: JointTrajectoryData, joint_name: str) -> ReferencePreview:
        """
        Parse ``reference_preview`` (its fields: ``JointTrajectoryReader``, ``from_message``).

        Raises ValueError naming what is wrong.
        """
        if joint_name not in message.joint_names:
            raise ValueError(f'no joint {joint_name!r} in {list(message.joint_names)}')
        index = message.joint_names.index(joint_name)
        points = message.positions
        if not points:
            raise ValueError('preview without points')
        start = message.sec + message.nanosec * 1e-9
        try:
            positions_array = np.fromiter((positions[index] for positions in points),
                                          float, len(points))
        except IndexError:
            raise ValueError('preview point without a position') from None
        times_array = np.fromiter((start + sec + nanosec * 1e-9 for sec, nanosec in
                                   message.offsets), float, len(points))
        if not np.all(np.abs(positions_array) <= MAX_ABS_POSITION):     # NaN fails too
            raise ValueError('non-finite or implausible preview position (|r| <= 2π rad '
                             'accepted)')
        if np.any(np.diff(times_array) <= 0.0):
            raise ValueError('preview times not strictly increasing')
        return cls(times_array, positions_array)

    @classmethod
    def constant(cls, time: float, position: float) -> ReferencePreview:
        """Make a single set-point from ``reference``, held for all later times."""
        return cls(np.array([time]), np.array([position]))

    def sample(self, times: np.ndarray, lead: float = 0.0) -> tuple[np.ndarray, bool]:
        """
        Return r at ``times`` interpolated, and whether a time lay beyond the preview.

        A preview may start up to ``lead`` [s] after ``times[0]`` without that counting (its
        first value held: in realtime the generator's clock can run a little ahead of the
        joint's stamps).
        """
        tolerance = 1e-6
        covered = (times[0] >= self.times[0] - lead - tolerance
                   and times[-1] <= self.times[-1] + tolerance)
        return np.interp(times, self.times, self.positions), not covered


class MvcControllerNode(Node):
    """
    Self-tuning joint controller: ``joint_states`` + reference + model → ``valve_command``.

    Parameters
    ----------
    **kwargs
        Forwarded to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    ValueError
        A parameter outside its range, or a malformed model file, at start.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('mvc_controller', **kwargs)
        self.declare_parameter('joint_name', 'pam_joint', ParameterDescriptor(
            description='name of the joint in JointState.name to control', read_only=True))
        law = self.declare_parameter('law', 'gpc', ParameterDescriptor(
            description='control law (one of: mvc, gpc, pid): mvc the paper\'s eqs. 21-32, '
                        'gpc generalized predictive control (default), pid the baseline')).value
        if law not in LAW_NAMES:
            raise ValueError(f'parameter law must be one of {", ".join(LAW_NAMES)}, got {law!r}')
        self._adaptive = self.declare_parameter('adaptive', True, ParameterDescriptor(
            description='true: use the newest arx_params; false: the fixed model file')).value
        self._model_timeout = self.declare_parameter(
            'model_timeout', 0.5, ParameterDescriptor(
                description='arx_params older than this (in joint_states time) are stale: '
                            'the last model is kept and a warning says so [s]',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=3600.0)]
            )).value
        self._diagnostics_decimation = self.declare_parameter(
            'diagnostics_decimation', 1, ParameterDescriptor(
                description='publish controller_diagnostics with every n-th valve_command only '
                            '(1: with each) [samples]',
                integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)])).value
        start_held = self.declare_parameter('start_held', False, ParameterDescriptor(
            description='start holding the valve at 5 V until ~/hold false releases it (a '
                        'first start on the real joint)', read_only=True)).value
        self._commands = 0                   # valve_command messages published so far
        self._holding = True                 # the last command was the 5 V hold
        self._holding_reason = 'no reference yet'   # why, for /diagnostics
        self._held = start_held              # the valve held at 5 V on request (~/hold)
        self._fallback_samples = 0           # samples on MVC's fallback law so far
        self._reported = (0, 0)              # (commands, fallback samples) at the last report
        self._last_sample_time: float | None = None   # joint_states time of it [s]
        self._configs = {name: declare_config(self, config_type(), f'{name}.')
                         for name, config_type in CONFIG_TYPES.items()}
        self._file_model = declare_model(self)
        # arx_params carry only coefficients: the structure is that of the model file, or of
        # the estimator's default model when neither node loaded one; labels of other orders
        # are rejected (model_from_labelled), counted in rejected_models.
        self._template = self._file_model or DEFAULT_INITIAL_MODEL
        if self._file_model is None:
            self.get_logger().warning(
                'no model file loaded (model.a, model.b unset): arx_params are read with the '
                'default structure (a1,a2,b1,b2, d=0, no integrator, Ts=0.01 s), others rejected'
                + ('' if self._adaptive else '; adaptive is false, so mvc/gpc hold 5 V'))
        if not math.isclose(self._configs['pid'].sample_time, self._template.sample_time):
            self.get_logger().warning(
                f'pid.sample_time {self._configs["pid"].sample_time} s differs from the model\'s '
                f'Ts {self._template.sample_time} s: the PID integrates with its own value')
        self._law_name = law
        self._law = self._make_law(law, self._configs)
        self._offsets = self._template.sample_time * np.arange(self._horizon() + 1)   # [s]
        self._joint = JointStateFilter(self.get_parameter('joint_name').value)
        # reference stamps in time order too (a new run after RESTART_SAMPLES back in a row)
        self._reference_order = JointStateFilter(self._joint.joint_name)
        self._read_reference = JointStateReader()
        self._read_preview = JointTrajectoryReader()
        self._read_params = LabelledArrayReader()
        self._estimate: ArxModel | None = None
        # joint_states time [s] when the last arx_params arrived (None: before any sample)
        self._estimate_time: float | None = None
        self._estimate_key: tuple[str, tuple[float, ...]] | None = None
        self._preview: ReferencePreview | None = None
        self._reference: ReferencePreview | None = None
        self._said: set[str] = set()
        self._stale = False
        self.counters = {'dropped_messages': 0, 'rejected_models': 0, 'preview_extended': 0,
                         'law_errors': 0}
        self._diagnostic_names = ('error', 'u_unsaturated', 'saturated', 'fallback', 'model_age',
                                  'law', 'holding', *self.counters, 'time_restarts')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # Every input as CDR bytes, read by pam_sim.cdr's readers (hot path: rclpy's Python
        # message costs more than the rest of a callback, ~0.3 ms for a 51-point preview).
        self.create_subscription(Float64MultiArray, Topics.ARX_PARAMS, self._on_arx_params,
                                 RELIABLE_QOS, raw=True)
        self.create_subscription(JointState, Topics.REFERENCE, self._on_reference, RELIABLE_QOS,
                                 raw=True)
        self.create_subscription(JointTrajectory, Topics.REFERENCE_PREVIEW, self._on_preview,
                                 RELIABLE_QOS, raw=True)
        self.create_subscription(JointState, Topics.JOINT_STATES, self._on_joint_state,
                                 SENSOR_QOS, raw=True)
        self._command_pub = self.create_publisher(Float64, Topics.VALVE_COMMAND, PUBLISHER_QOS)
        self._diagnostics_pub = LabelledPublisher(self.create_publisher(
            Float64MultiArray, Topics.CONTROLLER_DIAGNOSTICS, PUBLISHER_QOS),
            self._diagnostic_names)
        self._command = SerializedTemplate.float64()
        self.create_service(SetBool, '~/hold', self._on_hold)
        if self._held:
            self.get_logger().warning('start_held: holding the valve at 5 V until ~/hold false')

    # -- laws and parameters -------------------------------------------------------------------
    @staticmethod
    def _make_law(name: str, configs: dict[str, Any]) -> ControlLaw:
        if name == 'mvc':   # its fallback is tuned by the gpc.* parameters
            return make_law(name, configs[name], fallback=configs['gpc'])
        return make_law(name, configs[name])

    def _horizon(self) -> int:
        """H of the reference vector: GPC's N2 (also MVC's fallback), at least d + 1."""
        return max(self._configs['gpc'].horizon, self._template.delay + 1)

    @property
    def law(self) -> ControlLaw:
        """Return the active control law, for tests and in-process tools."""
        return self._law

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        values = {p.name: p.value for p in parameters}
        law = values.get('law', self._law_name)
        if law not in LAW_NAMES:
            return SetParametersResult(
                successful=False, reason=f'law must be one of {", ".join(LAW_NAMES)}, got {law!r}')
        timeout = values.get('model_timeout', self._model_timeout)
        if not (isinstance(timeout, float) and math.isfinite(timeout) and timeout > 0.0):
            return SetParametersResult(
                successful=False, reason=f'model_timeout must be > 0 s, got {timeout!r}')
        configs = dict(self._configs)
        for name, config_type in CONFIG_TYPES.items():
            result = refuse_invalid(config_type, f'{name}.')(parameters)
            if not result.successful:
                return result
            changes = {key[len(name) + 1:]: value for key, value in values.items()
                       if key.startswith(f'{name}.')}
            changes = {key: tuple(value) if isinstance(
                getattr(self._configs[name], key, None), tuple) else value
                for key, value in changes.items()}
            if changes:
                try:
                    configs[name] = dataclasses.replace(self._configs[name], **changes)
                except (ValueError, TypeError) as err:
                    return SetParametersResult(successful=False, reason=str(err))
        new_law = self._law
        if law != self._law_name or configs[law] is not self._configs[law] or (
                law == 'mvc' and configs['gpc'] is not self._configs['gpc']):
            try:
                new_law = self._make_law(law, configs)
            except (ValueError, TypeError) as err:
                return SetParametersResult(successful=False, reason=str(err))
        if new_law is not self._law:
            self.get_logger().info(f'control law {law} (re)configured')
        self._law, self._law_name, self._configs = new_law, law, configs
        self._adaptive = values.get('adaptive', self._adaptive)
        self._model_timeout = timeout
        # its range is checked by the descriptor, before this callback
        self._diagnostics_decimation = values.get('diagnostics_decimation',
                                                  self._diagnostics_decimation)
        return SetParametersResult(successful=True)

    def _on_hold(self, request: SetBool.Request, response: SetBool.Response
                 ) -> SetBool.Response:
        """``~/hold``: true holds the valve at 5 V until false resumes the law from rest."""
        response.success = True
        if request.data == self._held:
            if self._held:
                response.message = 'already holding the valve at 5 V'
            elif self._holding:
                response.message = f'not held on request (holding: {self._holding_reason})'
            else:
                response.message = f'not held on request: running {self._law_name}'
            return response
        self._held = request.data
        if self._held:
            response.message = 'holding the valve at 5 V on request until ~/hold false'
            self.get_logger().warning(response.message)
        else:
            # The law restarts from rest: GPC and MVC from their hold voltage (5 V unless
            # gpc.hold_voltage says otherwise), the PID with no integral; the reference's
            # step, if it moved meanwhile, enters through the law's own step shaping.
            self._law.reset()
            response.message = f'{self._law_name} resumed from 5 V'
            self.get_logger().info(response.message)
        return response

    # -- inputs --------------------------------------------------------------------------------
    def _say_once(self, key: str, text: str, info: bool = False) -> None:
        if key not in self._said:
            self._said.add(key)
            # two call sites: rclpy fixes a logging call site's severity at its first call
            if info:
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)

    def _on_arx_params(self, data: bytes) -> None:
        try:
            label, values = self._read_params(data)
        except ValueError as err:
            self.counters['rejected_models'] += 1
            self.get_logger().warning(f'rejected arx_params: {err}', throttle_duration_sec=5.0)
            return
        key = (label or '', values)
        if key != self._estimate_key:     # unchanged estimates (dead zone) need no rebuild
            try:
                model = model_from_labelled(labelled_values(label, values), self._template)
            except (ModelError, ValueError) as err:
                self.counters['rejected_models'] += 1
                self.get_logger().warning(f'rejected arx_params: {err}',
                                          throttle_duration_sec=5.0)
                return
            if self._estimate is None:
                self.get_logger().info('first arx_params received')
            self._estimate, self._estimate_key = model, key
            if self._adaptive:
                # The per-model work now, between samples, not on the next sample's path from
                # joint_states to valve_command; a failure is the next compute's to report.
                try:
                    self._law.prepare(model)
                except (ValueError, ArithmeticError, np.linalg.LinAlgError):
                    pass
        # Ages count in the loop's own time (joint_states stamps), whatever the node clock.
        latest = self._joint.last_time
        self._estimate_time = latest if math.isfinite(latest) else None
        if self._stale:
            self._stale = False
            self.get_logger().info('arx_params arrive again')

    def _on_reference(self, data: bytes) -> None:
        try:
            message = self._read_reference(data)
        except ValueError as err:
            self.counters['dropped_messages'] += 1
            self.get_logger().warning(f'dropped reference: {err}', throttle_duration_sec=5.0)
            return
        sample, reason = self._reference_order.accept(message)
        if sample is None:
            self.counters['dropped_messages'] += 1
            self.get_logger().warning(f'dropped reference: {reason}', throttle_duration_sec=5.0)
            return
        if sample.restarted:
            self.get_logger().warning(f'reference: {reason}')
        self._reference = ReferencePreview.constant(sample.time, sample.position)

    def _on_preview(self, data: bytes) -> None:
        try:
            self._preview = ReferencePreview.from_data(self._read_preview(data),
                                                       self._joint.joint_name)
        except ValueError as err:
            self.counters['dropped_messages'] += 1
            self.get_logger().warning(f'dropped reference_preview: {err}',
                                      throttle_duration_sec=5.0)

    # -- one control step ----------------------------------------------------------------------
    def _model(self, now: float) -> ArxModel | None:
        if self._estimate is not None and self._estimate_time is None:
            self._estimate_time = now            # arrived before the first sample
        if not self._adaptive:
            return self._file_model
        if self._estimate_time is not None and not self._stale and \
                now - self._estimate_time > self._model_timeout:
            self._stale = True
            self.get_logger().warning(
                f'no arx_params for more than {self._model_timeout} s: keeping the last model')
        if self._estimate is None and self._file_model is not None:
            # Before the first arx_params (a start, or a restart while the estimator runs on:
            # discovery may take seconds) the model file is the sane start, not 5 V.
            self._say_once('file-model', f'no arx_params yet: {self._law_name} runs on the '
                           'model file until they arrive', info=True)
            return self._file_model
        return self._estimate

    def _reference_vector(self, time: float) -> np.ndarray | None:
        source = self._preview if self._preview is not None else self._reference
        if source is None:
            return None
        horizon = self._horizon()
        if len(self._offsets) != horizon + 1:       # gpc.horizon changed
            self._offsets = self._template.sample_time * np.arange(horizon + 1)
        times = time + self._offsets
        reference, extended = source.sample(times, lead=self._template.sample_time)
        if extended and source is self._preview:
            self.counters['preview_extended'] += 1
        return reference

    @quiet_after_shutdown
    def _on_joint_state(self, data: bytes) -> None:
        sample, reason = self._joint.accept_bytes(data)
        if sample is None:
            self.get_logger().warning(f'dropped joint_states: {reason}',
                                      throttle_duration_sec=5.0)
            return
        if sample.restarted:
            self.get_logger().warning(reason)
            self._law.reset()
            if self._estimate_time is not None:
                self._estimate_time = sample.time
        now = self._last_sample_time = sample.time
        model = self._model(now)
        reference = self._reference_vector(sample.time)
        voltage, holding, computed = VALVE_CENTRE, True, False
        if self._held:
            self._holding_reason = 'held on request (~/hold)'
        elif reference is None:
            self._holding_reason = 'no reference yet'
            self._say_once('holding-reference', 'no reference yet: holding the valve at 5 V')
        else:
            try:
                # Without a model mvc/gpc return their hold voltage (5 V) and keep their history.
                voltage = self._law.compute(sample.position, reference, model)
                holding, computed = not self._law.diagnostics.model_ready, True
                self._fallback_samples += self._law.diagnostics.fallback
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
                self._holding_reason = f'{self._law_name} failed'
                self.counters['law_errors'] += 1
                self.get_logger().warning(f'{self._law_name} failed ({err}): 5 V',
                                          throttle_duration_sec=5.0)
            if computed and holding:
                why = self._holding_reason = ('no model file loaded' if self._file_model is None
                                              else 'the model is not usable')
                self._say_once(f'holding-model-{self._law_name}',
                               f'no usable model yet for {self._law_name} ({why}): holding the '
                               'valve at 5 V' + (' until arx_params arrive' if self._adaptive
                                                 else ''))
        if not math.isfinite(voltage):
            self.counters['law_errors'] += 1
            voltage = VALVE_CENTRE
        voltage = min(max(float(voltage), VALVE_MIN), VALVE_MAX)
        self._holding = holding
        self._command_pub.publish(self._command.fill(data=voltage))
        commands, self._commands = self._commands, self._commands + 1
        if commands % self._diagnostics_decimation == 0 and self._diagnostics_pub.subscribed:
            self._publish_diagnostics(sample.position, reference, voltage, holding, computed,
                                      now)

    diagnostic_task = 'self-tuning control'

    def diagnostic_status(self) -> NodeStatus:
        """Report the law, the model and holding state, the counters (pam_sim.diagnostics)."""
        commands = self._commands - self._reported[0]
        fallback_share = (self._fallback_samples - self._reported[1]) / max(commands, 1)
        self._reported = (self._commands, self._fallback_samples)
        age = (self._model_age(self._last_sample_time) if self._last_sample_time is not None
               else -1.0)
        faults = self._all_counters()
        warning = ''
        if self._commands == 0:
            warning = 'no joint_states yet: no valve_command sent'
        elif self._holding:
            warning = f'holding the valve at 5 V: {self._holding_reason}'
        elif self._adaptive and age > self._model_timeout:
            warning = f'no arx_params for {age:.1f} s: keeping the last model'
        elif fallback_share > 0.0:
            warning = (f'{self._law_name} refused to cancel B on {fallback_share:.0%} of the '
                       'samples since the last report: on its gpc fallback')
        return NodeStatus(
            message=f'{self._law_name} on the {"estimated" if self._adaptive else "fixed"} '
                    'model',
            values={'law': self._law_name, 'adaptive': self._adaptive,
                    'valve_commands': self._commands, 'holding': self._holding,
                    'fallback_share': fallback_share, 'model_age_s': age},
            faults=faults, warning=warning)

    def _publish_diagnostics(self, y: float, reference: np.ndarray | None, voltage: float,
                             holding: bool, computed: bool, now: float) -> None:
        error = float(reference[0] - y) if reference is not None else 0.0
        unsaturated, saturated, fallback = voltage, False, False
        if computed:
            law = self._law.diagnostics
            error, unsaturated = law.error, law.u_unsaturated
            saturated, fallback = law.saturated, law.fallback
        values = [error, unsaturated, float(saturated), float(fallback), self._model_age(now),
                  float(LAW_CODES[self._law_name]), float(holding),
                  *(float(v) for v in self._all_counters().values())]
        values = [v if math.isfinite(v) else 0.0 for v in values]
        self._diagnostics_pub.publish(self._diagnostic_names, values)

    def _model_age(self, now: float) -> float:
        """Return the joint_states time since the last arx_params [s] (-1 before the first)."""
        return (now - self._estimate_time) if self._estimate_time is not None else -1.0

    def _all_counters(self) -> dict[str, int]:
        """Return the node's counters with those its joint_states reader keeps."""
        counters = dict(self.counters)
        counters['dropped_messages'] += self._joint.dropped
        counters['time_restarts'] = self._joint.restarts
        return counters


def main(args: list[str] | None = None) -> int:
    """Run the ``mvc_controller`` node until SIGINT, SIGTERM or shutdown; exit 2 on bad input."""
    return run_node('mvc_controller', MvcControllerNode, args, startup_errors=(ValueError,))


if __name__ == '__main__':
    sys.exit(main())
