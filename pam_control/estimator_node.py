"""
The ``mrls_estimator`` node: online ARX estimation (paper eqs. 13-20) over topics.

A thin shell around :class:`pam_control.mrls.MrlsEstimator`: it pairs each ``joint_states``
sample ``y(k)`` with the ``valve_applied`` voltage received before it (the voltage held over
``[t_(k-1), t_k)``, the ARX regressor of eq. 8; ``msg_conventions.md`` "Timing"), feeds the pair
to the estimator and publishes the estimate on ``arx_params`` and its health on
``mrls_diagnostics``. The two topics have no order between them: a sample that arrives before
the voltage held over its period (no voltage since the previous sample) waits for it. The
message helpers here (labelled ``Float64MultiArray``, ``model.*`` parameters) are shared with
``mvc_controller``.
"""

from __future__ import annotations

import array
import dataclasses
import datetime
import functools
import math
import os
import sys
from pathlib import Path
from typing import Any, NamedTuple, Sequence

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from std_srvs.srv import Trigger

from pam_control.law_common import VALVE_MAX, VALVE_MIN
from pam_control.mrls import MrlsConfig, MrlsEstimator
from pam_identify.arx import ArxModel, ModelError
from pam_identify.model_file import MODEL_PARAMETER_PREFIX, model_from_parameters, save_model
from pam_sim.cdr import JointStateData, JointStateReader, SerializedTemplate, read_float64
from pam_sim.diagnostics import NodeStatus
from pam_sim.ros_common import (PUBLISHER_QOS, RELIABLE_QOS, SENSOR_QOS, Topics, declare_config,
                                quiet_after_shutdown, refuse_invalid, run_node)

__all__ = ['MrlsEstimatorNode', 'DEFAULT_INITIAL_MODEL', 'declare_model', 'labelled_array',
           'LabelledPublisher',
           'labelled_values', 'model_to_message', 'model_from_labelled', 'RESTART_JUMP',
           'RESTART_SAMPLES', 'JointSample',
           'JointStateFilter', 'main']

#: Initial model used when no model file is loaded (a one-time warning says so): a slow,
#: stable second-order ARX, ``d = 0``, ``Ts = 0.01 s``, poles 0.9 and 0.95, gain 0.2 rad/V, with
#: the configured ``initial_covariance``. It only seeds the estimate; load the model that
#: ``pam_identify --out`` wrote for a sane start on the real joint (DESIGN.md).
DEFAULT_INITIAL_MODEL = ArxModel(a=(-1.85, 0.855), b=(0.0005, 0.0005))

_MODEL_KEYS = {
    'a': 'a1..a_na of A(q^-1) = 1 + a1 q^-1 + ...',
    'b': 'b1..b_nb of B(q^-1) = b1 q^-1 + ... [rad/V]',
    'delay': 'extra dead time d [samples]',
    'integrator': 'true: the model acts on the output increments (A Δy = q^-d B u + c)',
    'offset': 'constant term c [rad per sample]',
    'sample_time': 'sample period Ts of the model [s]',
    'input_offset': 'valve voltage subtracted from the input, the closed centre [V]',
    'output_unit': "unit of y: 'rad' or 'deg'",
    'covariance': 'optional parameter covariance σ²(ΦᵀΦ)⁻¹, row-major n x n over [a, b, (c)]',
    'noise_variance': 'optional σ² of the equation error [output_unit²]: C0 = covariance / σ²',
}


def declare_model(node: Node) -> ArxModel | None:
    """
    Declare the ``model.*`` parameters of a model file; return the model, or None if unset.

    Raises
    ------
    ModelError
        When some ``model.*`` keys are given but they do not make a valid model (also: an
        ``input_offset`` outside the valve's 0..10 V).

    """
    values: dict[str, Any] = {}
    for key, text in _MODEL_KEYS.items():
        name = f'{MODEL_PARAMETER_PREFIX}.{key}'
        descriptor = ParameterDescriptor(
            name=name, description=f'model file (pam_identify --out): {text}',
            dynamic_typing=True, read_only=True)
        declared = node.declare_parameter(name, None, descriptor)
        if declared.type_ != Parameter.Type.NOT_SET:
            values[key] = declared.value
    if not values:
        return None
    model = model_from_parameters(values)
    if not VALVE_MIN <= model.input_offset <= VALVE_MAX:
        raise ModelError(f'model.input_offset {model.input_offset!r} V is outside the valve '
                         f'range {VALVE_MIN:g}..{VALVE_MAX:g} V')
    return model


@functools.lru_cache(maxsize=64)
def _layout(names: tuple[str, ...]) -> MultiArrayLayout:
    return MultiArrayLayout(dim=[MultiArrayDimension(label=','.join(names), size=len(names),
                                                     stride=len(names))])


def labelled_array(names: Sequence[str], values: Sequence[float]) -> Float64MultiArray:
    """Make a ``Float64MultiArray`` whose ``layout.dim[0].label`` is the comma-separated names."""
    if len(names) != len(values):
        raise ModelError(f'{len(names)} labels for {len(values)} values')
    return Float64MultiArray(layout=_layout(tuple(names)),
                             data=array.array('d', (float(v) for v in values)))


class LabelledPublisher:
    """
    Publishes labelled arrays on one topic (hot path).

    The message of a label set is serialised once (:class:`SerializedTemplate`): each publish
    writes the values into its bytes, the same message :func:`labelled_array` builds. Give the
    ``names`` known at start so that is done then, not on the first publish.
    """

    def __init__(self, publisher: Any, names: Sequence[str] | None = None) -> None:
        self._publisher = publisher
        self._template: SerializedTemplate | None = None
        self._names: tuple[str, ...] | None = None
        if names is not None:
            self._prepare(tuple(names))

    def _prepare(self, names: tuple[str, ...]) -> None:
        sentinels = SerializedTemplate.sentinels(len(names))
        self._template = SerializedTemplate(labelled_array(names, sentinels),
                                            {'data': sentinels}, stamped=False)
        self._names = names

    def publish(self, names: Sequence[str], values: Sequence[float]) -> None:
        """Publish ``values`` labelled ``names`` (same length)."""
        names = tuple(names)
        if names != self._names:
            self._prepare(names)
        if len(values) != len(names):
            raise ModelError(f'{len(names)} labels for {len(values)} values')
        self._publisher.publish(self._template.fill(data=values))

    @property
    def subscribed(self) -> bool:
        """Whether any subscriber is matched (diagnostics nobody reads are not built)."""
        return self._publisher.get_subscription_count() > 0


def labelled_values(label: str | None, values: Sequence[float]) -> dict[str, float]:
    """
    Return the name → value mapping of ``layout.dim[0].label`` and ``data``.

    ``label`` None: the array had no ``layout.dim`` (:class:`ModelError`, as for bad labels).
    """
    if label is None:
        raise ModelError('labelled array has no layout.dim[0].label')
    names = [name.strip() for name in label.split(',')]
    data = list(values)
    if len(names) != len(data) or len(set(names)) != len(names):
        raise ModelError(f'labels {names} do not match {len(data)} values')
    return dict(zip(names, data))


def model_to_message(model: ArxModel, with_offset: bool) -> Float64MultiArray:
    """``arx_params``: ``data = [a1..a_na, b1..b_nb, (c)]`` labelled ``a1,a2,b1,b2(,c)``."""
    return labelled_array(model.parameter_names(with_offset),
                          model.parameter_vector(with_offset))


def model_from_labelled(values: dict[str, float], template: ArxModel) -> ArxModel:
    """
    Rebuild a model from ``arx_params`` with the structure (d, Δ, Ts, units) of ``template``.

    ``values``: the name → value mapping of the message (:func:`labelled_values`). The labels
    carry no structure, so they must be the template's own parameter names,
    ``template.parameter_names()`` (``a1..a_na, b1..b_nb`` of its orders), with or without
    ``c``: an estimate of another structure (orders, and so most likely another delay or
    integrator too) is no model of the template's and raises ModelError, as a non-finite value
    does, or one beyond :data:`MAX_ABS_COEFFICIENT` (the estimator resets such an estimate
    itself: MrlsConfig.max_abs_parameter). Without ``c`` the offset is the template's.
    """
    names = list(values)
    expected = template.parameter_names(with_offset=False)
    if names != expected and names != expected + ['c']:
        integrator = 'integrator' if template.integrator else 'no integrator'
        raise ModelError(
            f'arx_params labels {",".join(names)} do not match this node\'s model structure '
            f'{",".join(expected)}[,c] (na={template.na}, nb={template.nb}, '
            f'd={template.delay}, {integrator}): give both nodes the same model file')
    for name, value in values.items():
        if not abs(value) <= MAX_ABS_COEFFICIENT:
            raise ModelError(f'arx_params {name} = {value!r} is beyond ±{MAX_ABS_COEFFICIENT:g} '
                             '(a diverged estimate)')
    a = tuple(values[name] for name in expected[:template.na])
    b = tuple(values[name] for name in expected[template.na:])
    offset = values.get('c', template.offset)
    return dataclasses.replace(template, a=a, b=b, offset=offset, covariance=None)


#: |coefficient| of an accepted arx_params at most: the core's divergence bound (1e6).
MAX_ABS_COEFFICIENT = MrlsConfig.max_abs_parameter
#: |angle| of an accepted joint state or set-point at most [rad]: the core's plausibility
#: bound, a turn (2π); a law fed 1e300 rad would sit on a valve rail for many seconds while
#: its history forgets it.
MAX_ABS_POSITION = MrlsConfig.max_abs_output

#: Stamps this much earlier than the previous one, RESTART_SAMPLES in a row and increasing,
#: start a new run (joint_sim restarted, /clock reset); a single one is an old message [s].
RESTART_JUMP = 1.0
RESTART_SAMPLES = 3


class JointSample(NamedTuple):
    """
    One accepted joint state: time [s], angle [rad], angular velocity [rad/s].

    ``restarted``: the first accepted sample of a new run (stamps went back by more than
    :data:`RESTART_JUMP`, :data:`RESTART_SAMPLES` times in a row); the history of the previous
    run no longer applies. (A named tuple: built on every sample, a frozen dataclass costs
    several times more.)
    """

    time: float
    position: float
    velocity: float
    restarted: bool = False


class JointStateFilter:
    """
    Accepts well-formed ``JointState`` samples of one joint in time order, counts the rest.

    It reads :class:`~pam_sim.cdr.JointStateData`: the fields of a serialised message
    (:meth:`accept_bytes`, raw subscriptions) or of a message (``JointStateData.from_message``).
    """

    def __init__(self, joint_name: str) -> None:
        self.joint_name = joint_name
        self._reader = JointStateReader()
        self.last_time = -math.inf
        self.dropped = 0
        self.restarts = 0
        self._new_run: list[float] = []     # stamps of a possible new run, oldest first [s]

    def accept(self, message: JointStateData) -> tuple[JointSample | None, str]:
        """
        Return the sample, or None and the reason it was dropped (counted in ``dropped``).

        A restarted sample comes with the reason (for a warning) and counts in ``restarts``.
        """
        sample, reason = self._parse(message)
        if sample is None:
            self.dropped += 1
        else:
            self.restarts += sample.restarted
            self.last_time = sample.time
        return sample, reason

    def accept_bytes(self, data: bytes) -> tuple[JointSample | None, str]:
        """Accept the bytes of a raw subscription as :meth:`accept` does; unreadable: dropped."""
        try:
            message = self._reader(data)
        except ValueError as err:
            self.dropped += 1
            return None, str(err)
        return self.accept(message)

    def read(self, message: JointStateData) -> tuple[JointSample | None, str]:
        """
        Return the sample, or None and why it is malformed: no time-order check, nothing counted.

        For messages taken one at a time, such as set-points.
        """
        names = message.name
        if self.joint_name not in names:
            return None, f'no joint {self.joint_name!r} in {list(names)}'
        index = names.index(self.joint_name)
        if index >= len(message.position):
            return None, f'joint state without a position for {self.joint_name!r}'
        position = float(message.position[index])
        velocity = (float(message.velocity[index]) if index < len(message.velocity)
                    else 0.0)
        if not abs(position) <= MAX_ABS_POSITION:      # NaN fails too
            kind = 'non-finite' if not math.isfinite(position) else 'implausible'
            return None, f'{kind} position {position!r} rad (|θ| <= 2π accepted)'
        if not math.isfinite(velocity):
            velocity = 0.0
        time = message.sec + message.nanosec * 1e-9
        return JointSample(time, position, velocity), ''

    def _parse(self, message: JointStateData) -> tuple[JointSample | None, str]:
        sample, reason = self.read(message)
        if sample is None:
            return None, reason
        time = sample.time
        if time < self.last_time - RESTART_JUMP:
            if self._new_run and time <= self._new_run[-1]:
                self._new_run = []
            self._new_run.append(time)
            if len(self._new_run) < RESTART_SAMPLES:
                return None, (f'stamp {time:.6f} s is {self.last_time - time:.3f} s before the '
                              'last one (an old message, or a new run if more follow)')
            self._new_run = []
            return sample._replace(restarted=True), (
                f'joint_states time went back from {self.last_time:.3f} s to {time:.3f} s: '
                'a new run, history restarted')
        if time <= self.last_time:
            return None, f'stamp {time:.6f} s not after the last one {self.last_time:.6f} s'
        self._new_run = []
        return sample, ''


_CONFIG_NAMES = frozenset(f.name for f in dataclasses.fields(MrlsConfig))
#: Counters of the node appended to the core's diagnostics on ``mrls_diagnostics``.
_NODE_COUNTERS = ('dropped_messages', 'unpaired_samples', 'reordered_samples', 'time_restarts',
                  'sample_gaps')
#: A joint_states stamp this many sample times after the previous one means a lost sample.
MAX_STAMP_GAP = 1.5
#: This many intervals in a row off the model's sample time by more than 25 %: a warning.
RATE_MISMATCH_SAMPLES = 10


def _coefficients(names: Sequence[str], values: Sequence[float]) -> str:
    """Format ``a1=-1.6, a2=0.68, ...`` for a log line."""
    return ', '.join(f'{name}={value:.6g}' for name, value in zip(names, values))


@functools.lru_cache(maxsize=8)
def _diagnostic_fields(kind: type) -> tuple[str, ...]:
    return tuple(item.name for item in dataclasses.fields(kind))


@functools.lru_cache(maxsize=8)
def _diagnostic_labels(fields: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(name.rstrip('_') for name in fields)


class MrlsEstimatorNode(Node):
    """
    Online MRLS estimation of the joint's ARX model from ``joint_states`` and ``valve_applied``.

    What persists over the node's life: every counter on ``mrls_diagnostics`` only grows. A
    settings change (any ``MrlsConfig`` parameter) goes on from the current estimate, its
    covariance, the forgetting state φ, λ, ν (eqs. 17-20) and the regressor history
    (:meth:`MrlsEstimator.reconfigured`); a change that sets ``phi0``, ``lambda0`` or ``nu0``
    itself restarts that part of the state from the new value. A time restart
    (``joint_states`` stamps back by more than :data:`RESTART_JUMP`: joint_sim restarted on the
    same joint) keeps the estimate, the covariance and the forgetting state too, which describe
    the joint, not the run; only the regressor history and the pairing, which belong to the old
    run's samples, start again (counted in ``time_restarts``).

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
        super().__init__('mrls_estimator', **kwargs)
        self.declare_parameter('joint_name', 'pam_joint', ParameterDescriptor(
            description='name of the joint in JointState.name to estimate', read_only=True))
        self._diagnostics_decimation = self.declare_parameter(
            'diagnostics_decimation', 1, ParameterDescriptor(
                description='publish mrls_diagnostics with every n-th arx_params only (1: with '
                            'each) [samples]',
                integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)])).value
        self._save_file = self.declare_parameter('save_model_file', '', ParameterDescriptor(
            description='model file that the ~/save_model service writes the current estimate '
                        'to (a params file like pam_identify --out writes; empty: the service '
                        'refuses)')).value
        self._config = declare_config(self, MrlsConfig())
        model = declare_model(self)
        if model is None:
            self.get_logger().warning(
                'no model file loaded (model.a, model.b unset): starting from the default '
                f'initial model a={DEFAULT_INITIAL_MODEL.a}, b={DEFAULT_INITIAL_MODEL.b}, d=0, '
                'Ts=0.01 s; pass --params-file <model.yaml> written by pam_identify --out')
            model = DEFAULT_INITIAL_MODEL
        self._estimator = MrlsEstimator(model, self._config)
        self._parameter_names = model.parameter_names(self._config.estimate_offset)
        self._joint = JointStateFilter(self.get_parameter('joint_name').value)
        self._last_voltage: float | None = None
        self._voltages_since_sample = 0
        self._pending: float | None = None      # y(k) whose voltage has not arrived yet [rad]
        # (y(k), u) paired with a late voltage, updated once the next voltage confirms it.
        self._tentative: tuple[float, float] | None = None
        self._last_stamp: float | None = None   # stamp of the previous accepted sample [s]
        self._sample_time = model.sample_time   # [s], the model's (fixed over the node's life)
        self._max_gap = MAX_STAMP_GAP * model.sample_time
        self._published = 0                     # arx_params published so far
        self._updates_at_reset = 0              # the core's updates at the last ~/reset
        self._reported_estimates = 0            # _published at the last /diagnostics
        self.dropped_inputs = 0
        self.voltages_received = 0
        self.unpaired_samples = 0
        self.reordered_samples = 0
        self.sample_gaps = 0
        self._off_rate = 0                      # consecutive intervals far from the model's Ts
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # valve_applied first: when both are ready in one wait, the older voltage is taken first.
        # Both as CDR bytes, read by pam_sim.cdr's readers (a Python message costs more).
        self.create_subscription(Float64, Topics.VALVE_APPLIED, self._on_valve_applied,
                                 RELIABLE_QOS, raw=True)
        self.create_subscription(JointState, Topics.JOINT_STATES, self._on_joint_state,
                                 SENSOR_QOS, raw=True)
        self._params_pub = LabelledPublisher(self.create_publisher(
            Float64MultiArray, Topics.ARX_PARAMS, PUBLISHER_QOS), self._parameter_names)
        self._diagnostics_pub = LabelledPublisher(self.create_publisher(
            Float64MultiArray, Topics.ESTIMATOR_DIAGNOSTICS, PUBLISHER_QOS))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/save_model', self._on_save_model)

    @property
    def estimator(self) -> MrlsEstimator:
        """Return the estimator core (for tests and in-process tools)."""
        return self._estimator

    @property
    def diagnostics(self) -> dict[str, float]:
        """Return the values ``mrls_diagnostics`` publishes now, by label."""
        return dict(zip(*self._diagnostic_values()))

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        result = refuse_invalid(MrlsConfig)(parameters)
        if not result.successful:
            return result
        changes = {p.name: p.value for p in parameters if p.name in _CONFIG_NAMES}
        if changes:
            try:
                config = dataclasses.replace(self._config, **changes)
                estimator = self._estimator.reconfigured(config)
            except (ValueError, TypeError) as err:
                return SetParametersResult(successful=False, reason=str(err))
            self._config, self._estimator = config, estimator
            self._parameter_names = estimator.model.parameter_names(config.estimate_offset)
            self.get_logger().info(f'estimator settings changed: {changes}')
        for parameter in parameters:     # its range is checked by the descriptor, before this
            if parameter.name == 'diagnostics_decimation':
                self._diagnostics_decimation = parameter.value
            elif parameter.name == 'save_model_file':
                self._save_file = parameter.value
        return result

    # -- services ------------------------------------------------------------------------------
    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        """``~/reset``: the estimate, its covariance and forgetting back to the model file's."""
        self._estimator.restart_estimate()
        self._updates_at_reset = self._estimator.diagnostics.updates
        response.success = True
        response.message = ('estimate restarted from the initial model '
                            f'({_coefficients(self._parameter_names, self._estimator.theta)}); '
                            'counters and regressor history kept')
        self.get_logger().info(response.message)
        return response

    def _on_save_model(self, _request: Trigger.Request, response: Trigger.Response
                       ) -> Trigger.Response:
        """``~/save_model``: write the current estimate and ``σ² C`` to ``save_model_file``."""
        response.success = False
        if not self._save_file:
            response.message = ('save_model_file is empty: set it first (ros2 param set '
                                f'{self.get_fully_qualified_name()} save_model_file '
                                '/path/model.yaml)')
            return response
        # '~' expanded, a relative path from the node's working directory, said absolute
        path = Path(os.path.abspath(os.path.expanduser(self._save_file)))
        problem = ('is a directory' if path.is_dir() else
                   f'{path.parent} is no directory' if not path.parent.is_dir() else '')
        updates = self._estimator.diagnostics.updates - self._updates_at_reset
        since = 'since the last ~/reset' if self._updates_at_reset else 'since the start'
        stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
        if not problem:
            try:
                save_model(path, self._estimator.model, comment=(
                    f'ARX model estimated online by {self.get_fully_qualified_name()} (MRLS, '
                    f'forgetting {self._config.forgetting}), {updates} updates {since}, '
                    f'{stamp}\nload with: --ros-args --params-file <this file>'))
            except (OSError, ValueError) as err:   # ValueError: a path rclpy accepts, the OS not
                problem = getattr(err, 'strerror', None) or str(err)
        if problem:
            response.message = f'could not write {path}: {problem}'
            self.get_logger().warning(response.message)
            return response
        response.success = True
        response.message = (f'estimate ({updates} updates {since}) written to {path} '
                            f'({_coefficients(self._parameter_names, self._estimator.theta)})')
        self.get_logger().info(response.message)
        return response

    def _check_rate(self, interval: float) -> None:
        """Warn when samples keep coming at another period than the model's ``sample_time``."""
        ts = self._sample_time
        self._off_rate = self._off_rate + 1 if abs(interval - ts) > 0.25 * ts else 0
        if self._off_rate == RATE_MISMATCH_SAMPLES:
            self.get_logger().warning(
                f'joint_states come every {interval * 1e3:.1f} ms but the model\'s sample_time '
                f'is {ts * 1e3:.1f} ms: the estimate describes another sampling (is the model '
                'file for this loop?)', throttle_duration_sec=30.0)

    def _on_valve_applied(self, data: bytes) -> None:
        try:
            voltage = read_float64(data)
        except ValueError as err:
            self.dropped_inputs += 1
            self.get_logger().warning(f'dropped valve_applied: {err}', throttle_duration_sec=5.0)
            return
        if not math.isfinite(voltage):
            self.dropped_inputs += 1
            self.get_logger().warning(f'dropped non-finite valve_applied {voltage!r}',
                                      throttle_duration_sec=5.0)
            return
        self._last_voltage = voltage
        self.voltages_received += 1
        if self._tentative is not None:
            # A second voltage after the late one: the late one was the sample's (not the
            # next period's, its own voltage lost), so the pair holds.
            self._estimator.update(*self._tentative)
            self._tentative = None
        elif self._pending is not None:
            # The sample overtook the voltage before it, or that voltage was lost and this is
            # the next period's: paired tentatively, updated only once the next voltage comes.
            self._tentative, self._pending = (self._pending, voltage), None
            self.reordered_samples += 1
            self._voltages_since_sample = 0
            self._publish()
            return
        self._voltages_since_sample += 1

    @quiet_after_shutdown
    def _on_joint_state(self, data: bytes) -> None:
        sample, reason = self._joint.accept_bytes(data)
        if sample is None:
            self.get_logger().warning(f'dropped joint_states: {reason}',
                                      throttle_duration_sec=5.0)
            return
        if sample.restarted:
            self.get_logger().warning(reason)
            # Same joint, new run: keep estimate, C, φ, λ, ν and the counters; forget the
            # regressor and the pairing (the old run's samples).
            self._estimator.break_history()
            self._pending, self._last_voltage, self._voltages_since_sample = None, None, 0
            self._tentative, self._last_stamp = None, None
        # Whatever cannot be paired for sure is skipped, and the regressor history is rebuilt
        # from the next consistent samples (no update mixes mismatched or missing history).
        consistent = True
        if self._last_stamp is not None:
            interval = sample.time - self._last_stamp
            if interval > self._max_gap:
                self.sample_gaps += 1           # samples lost in between
                consistent = False
            self._check_rate(interval)
        self._last_stamp = sample.time
        if self._tentative is not None:
            # No voltage since the tentative pair: the late voltage may have been this
            # sample's (the earlier one's lost); neither sample can be paired for sure.
            self._tentative = None
            self._skip(2)
            return
        if self._pending is not None:
            # Two samples with no voltage between them: the earlier one's is lost.
            self._pending = None
            self._skip(1)
        if self._last_voltage is None:
            self.unpaired_samples += 1          # start-up: nothing applied before this sample
            self._publish()
        elif self._voltages_since_sample == 0:
            if not consistent:
                self._estimator.break_history()
            self._pending = sample.position     # its voltage is still on the way
        elif not consistent:
            self._skip(0)                       # counted in sample_gaps
        elif self._voltages_since_sample > 1:
            # Several voltages (an early one, or extra commands): which one was held before
            # this sample is not known.
            self._skip(1)
        else:
            self._update(sample.position, self._last_voltage)

    def _skip(self, unpaired: int) -> None:
        """Count ``unpaired`` samples, break the regressor history, publish once."""
        self.unpaired_samples += unpaired
        self._voltages_since_sample = 0
        self._estimator.break_history()
        self._publish()

    def _update(self, y: float, voltage: float | None) -> None:
        """Eq. 8 regression step with y(k) [rad] and the voltage held before it [V]."""
        self._voltages_since_sample = 0
        if voltage is not None:
            self._estimator.update(y, voltage)
        self._publish()

    def _publish(self) -> None:
        # theta is [a.., b.., (c)] in the model's order: the names of model_to_message.
        self._params_pub.publish(self._parameter_names, self._estimator.theta)
        published, self._published = self._published, self._published + 1
        if published % self._diagnostics_decimation or not self._diagnostics_pub.subscribed:
            return
        self._diagnostics_pub.publish(*self._diagnostic_values())

    diagnostic_task = 'online ARX estimation (MRLS)'

    def diagnostic_status(self) -> NodeStatus:
        """Report the estimate, the estimator's figures and counters (pam_sim.diagnostics)."""
        names, values = self._diagnostic_values()
        figures = dict(zip(names, values))
        faults = {name: int(figures.pop(name)) for name in (
            'resets', 'skipped_nonfinite', 'dropped_messages', 'time_restarts', 'sample_gaps')}
        warning = '' if self._published > self._reported_estimates else (
            'no estimate since the last report: joint_states not arriving')
        self._reported_estimates = self._published
        return NodeStatus(
            message=f'{self._published} estimates, {int(figures["updates"])} updates '
                    f'(forgetting: {self._config.forgetting})',
            values={**dict(zip(self._parameter_names, self._estimator.theta.tolist())),
                    **figures},
            faults=faults, warning=warning)

    def _diagnostic_values(self) -> tuple[list[str], list[float]]:
        diagnostics = self._estimator.diagnostics
        fields = _diagnostic_fields(type(diagnostics))
        values = [getattr(diagnostics, name) for name in fields]
        keep = [isinstance(value, (bool, int, float)) for value in values]
        names = [label for label, kept in zip(_diagnostic_labels(fields), keep) if kept]
        values = [value for value, kept in zip(values, keep) if kept]
        names += _NODE_COUNTERS
        values += [self._joint.dropped + self.dropped_inputs, self.unpaired_samples,
                   self.reordered_samples, self._joint.restarts, self.sample_gaps]
        return names, values


def main(args: list[str] | None = None) -> int:
    """Run the ``mrls_estimator`` node until SIGINT, SIGTERM or shutdown; exit 2 on bad input."""
    return run_node('mrls_estimator', MrlsEstimatorNode, args, startup_errors=(ValueError,))


if __name__ == '__main__':
    sys.exit(main())
