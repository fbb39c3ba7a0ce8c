"""
The ``mrls_estimator`` node over real DDS: fed by an ARX plant, it recovers the plant.

A test-side node steps a known ARX plant in lockstep with the estimator: it publishes
``joint_states`` (y(k)), waits for the estimator's ``arx_params`` answer, then publishes
``valve_applied`` (the PRBS voltage u(k) held over the next period) and steps the plant, the
order joint_sim uses (msg_conventions.md "Timing").
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Iterator

import numpy as np
import pytest

from conftest import Spinner
from pam_identify.arx import ArxModel

pytestmark = pytest.mark.ros

TS = 0.01  # s
TRUTH = ArxModel(a=(-1.5, 0.7), b=(0.05, 0.03), delay=1)   # poles |z| = 0.84, gain 0.4 rad/V


class ArxStepper:
    """The difference equation of eq. 8 stepped one sample at a time, plus output noise."""

    def __init__(self, model: ArxModel, noise_std: float, seed: int) -> None:
        self.model = model
        self._rng = np.random.default_rng(seed)
        self._noise_std = noise_std
        self._y = [0.0] * model.na                     # y(k-1), y(k-2), ... (true)
        self._u = [0.0] * (model.delay + model.nb)     # u(k-1), u(k-2), ... (deviation)
        self.true_output = model.offset       # y(0) with everything before at rest

    def measured(self) -> float:
        """y(k) as the encoder would report it [rad]."""
        return self.true_output + self._noise_std * float(self._rng.standard_normal())

    def step(self, voltage: float) -> None:
        """Hold ``voltage`` [V] over [t_k, t_k+1) and advance to y(k+1)."""
        self._u.insert(0, voltage - self.model.input_offset)
        self._u.pop()
        self._y.insert(0, self.true_output)
        self._y.pop()
        lagged = self._u[self.model.delay:]
        self.true_output = (-float(np.dot(self.model.a, self._y))
                            + float(np.dot(self.model.b, lagged)) + self.model.offset)


def prbs(samples: int, bit_samples: int, amplitude: float, seed: int) -> np.ndarray:
    """Random binary ±amplitude around 5 V, each bit held ``bit_samples`` [V]."""
    bits = np.random.default_rng(seed).integers(0, 2, samples // bit_samples + 1)
    return 5.0 + amplitude * np.repeat(2.0 * bits - 1.0, bit_samples)[:samples]


def test_stepper_matches_arx_simulate() -> None:
    """The test plant is the shared ArxModel: same outputs as ``simulate`` for the same input."""
    model = ArxModel(a=(-1.5, 0.7), b=(0.05, 0.03), delay=1, offset=0.002)
    stepper = ArxStepper(model, 0.0, 0)
    voltages = prbs(200, 3, 0.5, 1)
    outputs = []
    for voltage in voltages:
        outputs.append(stepper.true_output)
        stepper.step(voltage)
    expected = model.simulate(voltages - 5.0)
    # simulate's y(k) includes the input at k through q^-(d+1): the same lag as the stepper.
    np.testing.assert_allclose(outputs, expected, atol=1e-12)


def joint_state(position: float, time_s: float, name: str = 'pam_joint') -> Any:
    from sensor_msgs.msg import JointState

    message = JointState(name=[name], position=[position], velocity=[0.0], effort=[0.0])
    message.header.stamp.sec = int(time_s)
    message.header.stamp.nanosec = int(round((time_s - int(time_s)) * 1e9))
    return message


def labelled(message: Any) -> dict[str, float]:
    return dict(zip(message.layout.dim[0].label.split(','), message.data))


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.001)
    return predicate()


class PlantSide:
    """The test side of the loop: publishers of joint_states / valve_applied, a recorder."""

    def __init__(self, context: Any) -> None:
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, Float64MultiArray

        from pam_sim.ros_common import RELIABLE_QOS

        self.node = Node('plant_side', context=context)
        self.states = self.node.create_publisher(JointState, 'joint_states', RELIABLE_QOS)
        self.applied = self.node.create_publisher(Float64, 'valve_applied', RELIABLE_QOS)
        self.params: list[Any] = []
        self.diagnostics: list[Any] = []
        self._lock = threading.Lock()
        self.node.create_subscription(Float64MultiArray, 'arx_params', self._keep(self.params),
                                      RELIABLE_QOS)
        self.node.create_subscription(Float64MultiArray, 'mrls_diagnostics',
                                      self._keep(self.diagnostics), RELIABLE_QOS)

    def _keep(self, store: list[Any]) -> Callable[[Any], None]:
        def callback(message: Any) -> None:
            with self._lock:
                store.append(message)
        return callback

    def matched(self) -> bool:
        return (self.states.get_subscription_count() > 0
                and self.applied.get_subscription_count() > 0
                and self.node.count_publishers('arx_params') > 0
                and self.node.count_publishers('mrls_diagnostics') > 0)

    def exchange(self, position: float, time_s: float, voltage: float | None = None,
                 timeout: float = 2.0) -> Any:
        """Publish y(k), wait for the estimator's answer, then publish u(k); the answer."""
        count = len(self.params)
        self.states.publish(joint_state(position, time_s))
        assert wait_for(lambda: len(self.params) > count, timeout), f'no answer at {time_s} s'
        if voltage is not None:
            from std_msgs.msg import Float64

            self.applied.publish(Float64(data=float(voltage)))
        return self.params[-1]


def make_estimator(context: Any, overrides: dict[str, Any]) -> Any:
    from rclpy.parameter import Parameter

    from pam_control.estimator_node import MrlsEstimatorNode

    return MrlsEstimatorNode(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in overrides.items()])


@pytest.fixture
def loop(ros_context: Any) -> Iterator[Callable[..., tuple[Any, PlantSide]]]:
    started: list[Spinner] = []

    def start(overrides: dict[str, Any]) -> tuple[Any, PlantSide]:
        estimator = make_estimator(ros_context, overrides)
        plant = PlantSide(ros_context)
        spinner = Spinner(ros_context, (estimator, plant.node))
        started.append(spinner.__enter__())
        assert wait_for(plant.matched, 20.0), 'estimator and plant side did not match'
        return estimator, plant

    yield start
    for spinner in started:
        spinner.__exit__()


START = {'model.a': [-1.0, 0.2], 'model.b': [0.1, 0.0], 'model.delay': 1,
         'model.sample_time': TS, 'dead_zone': 0.0, 'initial_covariance': 100.0}


@pytest.mark.parametrize('estimate_offset, offset', [(False, 0.0), (True, 0.004)],
                         ids=['a1,a2,b1,b2', 'a1,a2,b1,b2,c'])
def test_estimator_fed_by_arx_plant_recovers_it(loop: Any, estimate_offset: bool,
                                                offset: float) -> None:
    """
    The estimator recovers a known ARX plant over topics.

    PRBS ±0.5 V (30 ms bits), 1e-4 rad output noise, 1500 samples over topics: every
    coefficient within 2 % of the truth, labels in the contract's order.
    """
    truth = ArxModel(a=TRUTH.a, b=TRUTH.b, delay=TRUTH.delay, offset=offset)
    estimator, plant = loop({**START, 'estimate_offset': estimate_offset})
    stepper = ArxStepper(truth, noise_std=1e-4, seed=3)
    voltages = prbs(1500, 3, 0.5, seed=4)
    for k, voltage in enumerate(voltages):
        answer = plant.exchange(stepper.measured(), 50.0 + k * TS, voltage)
        stepper.step(voltage)
    estimate = labelled(answer)
    names = truth.parameter_names(estimate_offset)
    assert list(estimate) == names
    assert answer.layout.dim[0].size == len(names)
    for name, true_value in zip(names, truth.parameter_vector(estimate_offset)):
        assert estimate[name] == pytest.approx(true_value, rel=0.02), (name, estimate)
    diagnostics = labelled(plant.diagnostics[-1])
    assert diagnostics['updates'] > 1000
    assert diagnostics['dropped_messages'] == 0
    # Only the first sample has no voltage before it; a sample that overtook its voltage on
    # the other topic (reordered_samples) waited for it and was paired right.
    assert diagnostics['unpaired_samples'] == 1, diagnostics
    assert abs(diagnostics['prediction_error']) < 1e-3
    # The data shrank C below its start, 100·I over 4 (5) parameters.
    assert 0.0 < diagnostics['covariance_trace'] < 100.0 * len(names), diagnostics


def test_bad_messages_dropped_counted_and_estimate_kept(loop: Any) -> None:
    """
    Garbage samples are dropped and counted, the estimate stays finite.

    NaN / inf angles, a wrong joint name, an empty JointState, an old stamp and a NaN voltage
    are dropped and counted; the node answers the next good sample with a finite estimate.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    estimator, plant = loop(dict(START))
    plant.exchange(0.0, 10.0, 5.5)
    plant.exchange(0.01, 10.01, 5.5)
    bad = [joint_state(math.nan, 10.02), joint_state(math.inf, 10.03),
           joint_state(0.0, 10.04, name='other_joint'), JointState(),
           joint_state(0.0, 9.5)]                      # out of order (by less than 1 s)
    for count, message in enumerate(bad, start=1):
        # one at a time: the sensor-data QoS queue (depth 5, best effort) may drop a burst
        plant.states.publish(message)
        assert wait_for(lambda: estimator._joint.dropped == count, 5.0), count
    plant.applied.publish(Float64(data=math.nan))
    assert wait_for(lambda: estimator._joint.dropped == len(bad)
                    and estimator.dropped_inputs == 1, 5.0)
    answer = plant.exchange(0.02, 10.05, 5.5)
    assert np.all(np.isfinite(answer.data)) and list(answer.data) != []
    diagnostics = labelled(plant.diagnostics[-1])
    assert diagnostics['dropped_messages'] == len(bad) + 1
    assert diagnostics['skipped_nonfinite'] == 0       # nothing bad reached the core
    # Stamps more than 1 s back three times in a row are a new run (joint_sim restarted): the
    # third is accepted, the estimate kept, and it is unpaired (no voltage of the new run yet).
    estimate = list(answer.data)
    for time_s in (0.0, 0.01):
        plant.states.publish(joint_state(0.0, time_s))
        assert wait_for(lambda: estimator._joint.dropped == len(bad) + 1 + round(time_s * 100),
                        5.0)
    answer = plant.exchange(0.0, 0.02, 5.5)
    diagnostics = labelled(plant.diagnostics[-1])
    assert diagnostics['time_restarts'] == 1 and diagnostics['dropped_messages'] == len(bad) + 3
    assert list(answer.data) == estimate
    answer = plant.exchange(0.01, 0.03, 5.5)
    assert labelled(plant.diagnostics[-1])['unpaired_samples'] == 2   # start-up + restart


def test_without_model_file_warns_once_and_starts_from_default(ros_context: Any,
                                                               capfd: Any) -> None:
    from pam_control.estimator_node import DEFAULT_INITIAL_MODEL

    estimator = make_estimator(ros_context, {})
    try:
        assert estimator.estimator.model.a == DEFAULT_INITIAL_MODEL.a
        assert estimator.estimator.model.b == DEFAULT_INITIAL_MODEL.b
    finally:
        estimator.destroy_node()
    assert capfd.readouterr().err.count('no model file loaded') == 1


def test_model_noise_variance_sets_c0_and_survives_a_covariance_scale_change(
        ros_context: Any) -> None:
    """C0 = model.covariance / model.noise_variance; changing covariance_scale keeps C."""
    from rclpy.parameter import Parameter

    covariance = np.diag([4e-4, 3e-4, 2e-9, 1e-9])
    estimator = make_estimator(ros_context, {
        **START, 'model.covariance': covariance.ravel().tolist(),
        'model.noise_variance': 2.5e-6})
    try:
        np.testing.assert_allclose(estimator.estimator.covariance, covariance / 2.5e-6)
        result = estimator.set_parameters([Parameter('covariance_scale', value=1.0)])[0]
        assert result.successful, result.reason
        np.testing.assert_allclose(estimator.estimator.covariance, covariance / 2.5e-6,
                                   rtol=1e-12)
    finally:
        estimator.destroy_node()


@pytest.mark.parametrize('overrides, fragment', [
    ({'forgetting_factor': 0.2}, 'forgetting_factor'),
    ({'forgetting': 'sometimes'}, 'forgetting'),
    ({'model.a': [-1.5, 0.7]}, "'b'"),
    ({'model.a': [-1.5, 0.7], 'model.b': [0.1, 0.1], 'model.input_offset': 50.0},
     'input_offset'),
], ids=['lambda-out-of-range', 'unknown-forgetting', 'model-without-b', 'input-offset-50V'])
def test_bad_parameter_at_start_exits_2(overrides: dict[str, Any], fragment: str,
                                        capfd: Any) -> None:
    from pam_control.estimator_node import main

    args = ['--ros-args']
    for name, value in overrides.items():
        args += ['-p', f'{name}:={value}']
    assert main(args) == 2
    out, err = capfd.readouterr()
    assert out == '' and len(err.strip().splitlines()) == 1 and fragment in err, (out, err)


def test_unreadable_params_file_exits_2_without_traceback(tmp_path: Any, capfd: Any) -> None:
    from pam_control.estimator_node import main

    bad = tmp_path / 'bad.yaml'
    bad.write_text('nonsense: [\n')
    for path in (bad, tmp_path / 'missing.yaml'):
        assert main(['--ros-args', '--params-file', str(path)]) == 2
        out, err = capfd.readouterr()
        # rcl logs its own line first; ours is the last, naming the file
        assert out == '' and 'Traceback' not in err, (out, err)
        last_line = err.strip().splitlines()[-1]
        assert last_line.startswith('mrls_estimator: error: bad arguments:'), err
        assert str(path) in err


def test_runtime_parameter_change(loop: Any) -> None:
    """
    The forgetting factor can be set at run time, within its range only.

    A valid λ takes effect (diagnostics show it); λ outside (0, 1] is refused, with a reason,
    and leaves the estimator as it was.
    """
    from rclpy.parameter import Parameter

    estimator, plant = loop({**START, 'forgetting': 'fixed', 'forgetting_factor': 0.99})
    plant.exchange(0.0, 1.0, 5.5)
    covariance, theta = estimator.estimator.covariance, estimator.estimator.theta
    result = estimator.set_parameters([Parameter('forgetting_factor', value=0.97)])[0]
    assert result.successful, result.reason
    # The recursion goes on from the same estimate and covariance (not rescaled, not reset).
    np.testing.assert_allclose(estimator.estimator.covariance, covariance, rtol=1e-12)
    np.testing.assert_array_equal(estimator.estimator.theta, theta)
    plant.exchange(0.0, 1.01, 5.5)
    assert labelled(plant.diagnostics[-1])['forgetting'] == pytest.approx(0.97)
    core = estimator.estimator
    for bad in (0.0, -0.5, 1.5):
        result = estimator.set_parameters([Parameter('forgetting_factor', value=bad)])[0]
        assert not result.successful and result.reason
        assert estimator.get_parameter('forgetting_factor').value == pytest.approx(0.97)
        assert estimator.estimator is core
    result = estimator.set_parameters([Parameter('forgetting', value='sometimes')])[0]
    assert not result.successful and 'forgetting' in result.reason


def test_params_file_loads_and_names_only_declared_parameters(tmp_path: Any) -> None:
    """
    The shipped parameter file loads.

    ``params/mrls_estimator.yaml`` loads with ``--params-file`` (namespaced too) and every
    value in it is a declared parameter holding that value.
    """
    from pathlib import Path

    import rclpy
    import yaml
    from rclpy.context import Context

    from pam_control.estimator_node import MrlsEstimatorNode

    path = Path(__file__).resolve().parents[1] / 'params' / 'mrls_estimator.yaml'
    (section,) = yaml.safe_load(path.read_text()).values()
    values = dict(section['ros__parameters'])
    values['forgetting_factor'] = 0.95          # not the default: shows the file is applied
    edited = tmp_path / 'mrls_estimator.yaml'
    edited.write_text(yaml.safe_dump({'/**/mrls_estimator': {'ros__parameters': values}}))
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(edited),
                                      '-r', '__ns:=/pam'])
    try:
        node = MrlsEstimatorNode(context=context)
        for name, value in values.items():
            assert node.get_parameter(name).value == pytest.approx(value), name
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def documented_defaults(node_name: str) -> dict[str, str]:
    """Parameter → default as written in msg_conventions.md's section for ``node_name``."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / 'msg_conventions.md').read_text()
    section = text.split(f'### {node_name}\n', 1)[1]
    section = re.split(r'\n##', section, maxsplit=1)[0]
    rows = re.findall(r'^\| `([^`]+)` \| [^|]+ \| ([^|]+) \|', section, flags=re.M)
    return {name: default.strip() for name, default in rows}


def same_value(documented: str, value: Any) -> bool:
    """Tell if a documented value (``0.99``, ``true``, ```gpc```, ``[-0.8]``) equals ``value``."""
    documented = documented.strip('`')
    if isinstance(value, bool):
        return documented == ('true' if value else 'false')
    if isinstance(value, (int, float)):
        return float(documented) == pytest.approx(value, rel=1e-5)
    if isinstance(value, str):
        return documented == value or (value == '' and documented == "''")
    items = [v for v in documented.strip('[]').split(',') if v.strip()]
    return len(items) == len(value) and all(same_value(v, w) for v, w in zip(items, value))


def check_docs_and_params_file(node: Any, node_name: str) -> None:
    """msg_conventions.md and params/<node>.yaml give every parameter its declared default."""
    from pathlib import Path

    import yaml

    documented = documented_defaults(node_name)
    declared = {name for name in node._parameters
                if name not in ('use_sim_time', 'start_type_description_service')
                and not name.startswith('model.')}
    assert declared <= set(documented), declared - set(documented)
    for name in declared:
        assert same_value(documented[name], node.get_parameter(name).value), name
    path = Path(__file__).resolve().parents[1] / 'params' / f'{node_name}.yaml'
    (section,) = yaml.safe_load(path.read_text()).values()
    stack = [('', section['ros__parameters'])]
    in_file = {}
    while stack:
        prefix, tree = stack.pop()
        for key, value in tree.items():
            if isinstance(value, dict):
                stack.append((f'{prefix}{key}.', value))
            else:
                in_file[prefix + key] = value
    assert set(in_file) == declared
    for name, value in in_file.items():
        assert node.get_parameter(name).value == pytest.approx(value), name


def test_docs_and_params_file_match_the_declared_defaults(ros_context: Any) -> None:
    estimator = make_estimator(ros_context, {})
    try:
        check_docs_and_params_file(estimator, 'mrls_estimator')
    finally:
        estimator.destroy_node()


def test_lost_voltages_and_samples_never_pair_a_mismatched_regressor(loop: Any) -> None:
    """
    Lost messages over DDS leave the estimate on the truth.

    Every 37th valve_applied and every 53rd joint_states lost (stamp gap of 2 Ts): the node
    skips what it cannot pair and rebuilds the history, so the estimate stays on the truth
    (0.1 %) and φ does not collapse. Before, a lost voltage paired every later sample with the
    voltage after it: b1, b2 = 0.019, 0.065 for 0.05, 0.03, φ down to 0.056.
    """
    from std_msgs.msg import Float64

    estimator, plant = loop(dict(START))
    stepper = ArxStepper(TRUTH, noise_std=1e-4, seed=5)
    voltages = prbs(1500, 3, 0.5, seed=6)
    forgetting = []
    for k, voltage in enumerate(voltages):
        if k % 53 != 52:
            count = len(plant.diagnostics)
            plant.states.publish(joint_state(stepper.measured(), 50.0 + k * TS))
            assert wait_for(lambda: estimator._joint.last_time >= 50.0 + (k - 0.5) * TS, 2.0), k
        if k % 37 != 36:
            received = estimator.voltages_received
            plant.applied.publish(Float64(data=float(voltage)))
            assert wait_for(lambda: estimator.voltages_received > received, 2.0), k
        stepper.step(voltage)
        if k > 500 and len(plant.diagnostics) > count:
            forgetting.append(labelled(plant.diagnostics[-1])['forgetting'])
    estimate = estimator.estimator.theta
    np.testing.assert_allclose(estimate, TRUTH.a + TRUTH.b, rtol=0.05, atol=0.002)
    # φ of this start (C0 = 100·I) dips to 0.2 on clean data too; before, to 0.056.
    assert min(forgetting) > 0.15, min(forgetting)
    diagnostics = labelled(plant.diagnostics[-1])
    assert diagnostics['sample_gaps'] == 1500 // 53
    assert diagnostics['unpaired_samples'] >= 1500 // 37, diagnostics
    assert diagnostics['updates'] > 1000, diagnostics


#: Labels of mrls_diagnostics that are not counters (states and the last error).
STATE_LABELS = ('prediction_error', 'forgetting', 'covariance_trace', 'lambda', 'nu')


def test_counters_and_forgetting_state_survive_settings_changes_and_restarts(loop: Any) -> None:
    """
    Over the node's life the counters on mrls_diagnostics never go back.

    300 samples (adaptive forgetting; dead zone 1e-4 rad, so samples skip too), then dead_zone
    and rho set through the node's parameter service, 100 samples, a new run (stamps 49 s
    back), 100 samples: every counter is non-decreasing over all messages, and right after the
    change φ, λ, ν, trace(C), the estimate and the counters are the ones before and the next
    sample is used (the regressor history went over); after the restart the state is the one
    before (no update in between: the regressor refills). Before, either rebuilt the core:
    counters back to 0, φ, λ, ν back to phi0, lambda0, nu0.
    """
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    estimator, plant = loop({**START, 'dead_zone': 1e-4})
    stepper = ArxStepper(TRUTH, noise_std=1e-4, seed=7)
    voltages = iter(prbs(600, 3, 0.5, seed=8))

    def run(samples: int, start_s: float) -> Any:
        for k in range(samples):
            voltage = next(voltages)
            answer = plant.exchange(stepper.measured(), start_s + k * TS, voltage)
            stepper.step(voltage)
        return answer

    def same_state(before: dict[str, float], after: dict[str, float]) -> None:
        for name in ('forgetting', 'lambda', 'nu'):
            assert after[name] == before[name], (name, before, after)
        assert after['covariance_trace'] == pytest.approx(before['covariance_trace'], rel=1e-9)

    answer = run(300, 50.0)
    before = labelled(plant.diagnostics[-1])
    assert before['updates'] > 100 and before['dead_zone_skips'] > 0, before
    # the forgetting state has moved off its start (phi0 1, lambda0 1e-3, nu0 1e-6)
    assert before['forgetting'] < 1.0 and before['lambda'] != 1e-3 and before['nu'] != 1e-6
    client = AsyncParameterClient(plant.node, 'mrls_estimator')
    assert client.wait_for_services(timeout_sec=10.0)
    future = client.set_parameters([Parameter('dead_zone', value=5e-5),
                                    Parameter('rho', value=0.98)])
    assert wait_for(future.done, 5.0)
    assert all(result.successful for result in future.result().results), future.result()
    assert estimator.estimator.config.dead_zone == 5e-5 and estimator.estimator.config.rho == 0.98
    now = estimator.diagnostics                      # right after the change, before a sample
    same_state(before, now)
    assert {name: now[name] for name in before if name not in STATE_LABELS} == {
        name: before[name] for name in before if name not in STATE_LABELS}
    np.testing.assert_allclose(estimator.estimator.theta, answer.data, rtol=1e-12)
    answer = run(1, 53.0)            # the regressor history went over: this sample counts
    after = labelled(plant.diagnostics[-1])
    assert (after['updates'] + after['dead_zone_skips']
            == before['updates'] + before['dead_zone_skips'] + 1), (before, after)
    answer = run(99, 53.01)
    before, estimate = labelled(plant.diagnostics[-1]), list(answer.data)
    for time_s in (4.0, 4.01):                      # the first two of a new run: dropped
        plant.states.publish(joint_state(0.0, time_s))
    assert wait_for(lambda: estimator._joint.dropped == 2, 5.0)
    answer = run(1, 4.02)
    after = labelled(plant.diagnostics[-1])
    assert after['time_restarts'] == 1
    same_state(before, after)
    assert list(answer.data) == estimate
    run(100, 4.03)
    last = labelled(plant.diagnostics[-1])
    assert last['updates'] > before['updates'] + 50, (before, last)
    assert last == estimator.diagnostics
    series = [labelled(message) for message in plant.diagnostics]
    for name in (label for label in series[0] if label not in STATE_LABELS):
        values = [diagnostics[name] for diagnostics in series]
        assert all(a <= b for a, b in zip(values, values[1:])), (name, values)


def test_samples_at_another_rate_than_the_model_are_warned(loop: Any, capfd: Any) -> None:
    """A model of 20 ms fed 10 ms samples: one warning, naming both periods."""
    estimator, plant = loop({**START, 'model.sample_time': 0.02})
    stepper = ArxStepper(TRUTH, noise_std=1e-4, seed=9)
    for k, voltage in enumerate(prbs(40, 3, 0.5, seed=10)):
        plant.exchange(stepper.measured(), 50.0 + k * TS, voltage)
        stepper.step(voltage)
    err = capfd.readouterr().err
    assert err.count('joint_states come every 10.0 ms but the model\'s sample_time is '
                     '20.0 ms') == 1, err
