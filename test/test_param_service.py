"""
Parameters changed at run time over the rclpy parameter services, from a client in the test.

Each node runs as its console script in a process of its own. A valid value takes effect
(``get_parameters`` reads it back, and the behaviour changes where a topic shows it); an invalid
one is refused with a reason and leaves the value as it was.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from pam_sim.parameters import near_miss, spec
from process_harness import (Observer, ParameterClient, PControllerRun, ProcessHarness,
                             labelled, require_scripts, sample_state)

pytestmark = pytest.mark.ros


def check_refused(client: ParameterClient, name: str, bad_values: list[Any]) -> None:
    """Every value in ``bad_values`` is refused with a reason; the parameter keeps its value."""
    before = client.get(name)
    for bad in bad_values:
        successful, reason = client.set(name, bad)
        assert not successful, f'{name}={bad!r} accepted'
        assert reason.strip(), f'{name}={bad!r} refused without a reason'
        assert client.get(name) == before, f'{name} changed by a refused {bad!r}'


def describe(observer: Observer, node_name: str, names: list[str]) -> dict[str, Any]:
    """``/<node>/describe_parameters``: name -> ParameterDescriptor, as ``ros2 param describe``."""
    from rcl_interfaces.srv import DescribeParameters

    client = observer.node.create_client(DescribeParameters,
                                         f'/{node_name}/describe_parameters')
    response = observer.call(client, DescribeParameters.Request(names=names), timeout=20.0)
    return dict(zip(names, response.descriptors))


@dataclass(frozen=True)
class Bounds:
    """Every kind of bound a spec can give, declared by :func:`declare_config`."""

    closed: float = field(default=0.5, metadata=spec('s', 'closed range', 0.0, 1.0))
    open_low: float = field(default=0.2, metadata=spec(
        's', 'exclusive minimum and a maximum', 0.0, 3600.0, exclusive_minimum=True))
    low_only: float = field(default=2.0, metadata=spec('V', 'a minimum only', 0.5))
    high_only: float = field(default=-1.0, metadata=spec('', 'a maximum only', maximum=0.0))
    open_low_only: float = field(default=1.0, metadata=spec(
        'Pa', 'an exclusive minimum only', 0.0, exclusive_minimum=True))
    count: int = field(default=3, metadata=spec('', 'an int with a minimum only', 1))
    count_open: int = field(default=3, metadata=spec(
        '', 'an int > 0 and <= 10', 0, 10, exclusive_minimum=True))
    times: tuple[float, ...] = field(default=(1.0, 2.0), metadata=spec(
        's', 'an array with a minimum', 0.0))


def test_every_bound_is_described_and_enforced(isolated_ros) -> None:
    """
    ``describe_parameters`` states each spec's range; values outside it are refused.

    A FloatingPointRange where it says the spec exactly (a missing bound is ±inf), none for
    an exclusive minimum; the text of every bound in ``additional_constraints``.
    """
    import rclpy

    from pam_sim.ros_common import declare_config, refuse_invalid

    server = rclpy.create_node('bounded', context=isolated_ros.context)
    declare_config(server, Bounds())
    server.add_on_set_parameters_callback(refuse_invalid(Bounds))
    isolated_ros.spin(server)
    with Observer(isolated_ros.domain_id) as observer:
        described = describe(observer, 'bounded', [
            'closed', 'open_low', 'low_only', 'high_only', 'open_low_only', 'count',
            'count_open', 'times'])

        def float_range(name: str) -> tuple[float, float] | None:
            ranges = described[name].floating_point_range
            return (ranges[0].from_value, ranges[0].to_value) if ranges else None

        def int_range(name: str) -> tuple[int, int]:
            ranges = described[name].integer_range
            return ranges[0].from_value, ranges[0].to_value

        assert float_range('closed') == (0.0, 1.0)
        assert float_range('low_only') == (0.5, math.inf)
        assert float_range('high_only') == (-math.inf, 0.0)
        assert float_range('open_low') is None and float_range('open_low_only') is None
        assert int_range('count') == (1, 2 ** 63 - 1)
        assert int_range('count_open') == (1, 10)
        assert {name: d.additional_constraints for name, d in described.items()} == {
            'closed': '>= 0.0 s and <= 1.0 s', 'open_low': '> 0.0 s and <= 3600.0 s',
            'low_only': '>= 0.5 V', 'high_only': '<= 0.0', 'open_low_only': '> 0.0 Pa',
            'count': '>= 1', 'count_open': '> 0 and <= 10',
            'times': 'each element >= 0.0 s'}

        client = ParameterClient(observer, 'bounded')
        for name, bad, good in [('closed', 1.5, 0.9), ('open_low', 0.0, 1e-6),
                                ('low_only', 0.4, 0.5), ('high_only', 1e-3, -5.0),
                                ('open_low_only', 0.0, 1e-9), ('count', 0, 1),
                                ('count_open', 0, 10), ('times', [1.0, -1.0], [0.0, 3.0])]:
            check_refused(client, name, [bad])
            successful, reason = client.set(name, good)
            assert successful, (name, good, reason)
            assert client.get(name) == pytest.approx(good)


def test_an_array_element_out_of_range_is_refused_at_start() -> None:
    """``-p times:=[1.0,-1.0]`` reaches the node as an ``array.array``: still checked."""
    import rclpy
    from rclpy.context import Context

    from pam_sim.ros_common import declare_config

    context = Context()
    rclpy.init(context=context, args=['--ros-args', '-p', 'times:=[1.0, -1.0]'])
    node = rclpy.create_node('bounded', context=context)
    try:
        with pytest.raises(ValueError, match=r'times must be >= 0.0 s, got -1.0'):
            declare_config(node, Bounds())
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_estimator_forgetting_factor_at_run_time(tmp_path: Path) -> None:
    """λ in (0, 1]: 0.97 takes effect (diagnostics show it); 0, −0.5, 1.5, NaN are refused."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    require_scripts('mrls_estimator')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        estimator = harness.start('mrls_estimator', params={'forgetting': 'fixed',
                                                            'forgetting_factor': 0.99})
        observer.subscribe('mrls_diagnostics', Float64MultiArray)
        states = observer.publisher('joint_states', JointState)
        applied = observer.publisher('valve_applied', Float64)
        client = ParameterClient(observer, 'mrls_estimator')
        assert client.get('forgetting_factor') == pytest.approx(0.99), harness.outputs()

        def feed(samples: int, start: int) -> None:
            # A slow oscillation about 5 V: enough excitation to pass the dead zone.
            for k in range(start, start + samples):
                applied.publish(Float64(data=5.0 + 0.5 * math.sin(0.3 * k)))
                states.publish(sample_state(0.2 * math.sin(0.1 * k), k))
                time.sleep(0.01)

        assert observer.wait_for(
            lambda: observer.node.count_publishers('/mrls_diagnostics') > 0
            and states.get_subscription_count() > 0 and applied.get_subscription_count() > 0,
            timeout=20.0), harness.outputs()
        feed(30, 0)
        assert observer.wait_for_messages('mrls_diagnostics', 10, timeout=10.0), \
            harness.outputs()
        assert labelled(observer.received('mrls_diagnostics')[-1].message)['forgetting'] == \
            pytest.approx(0.99)

        successful, reason = client.set('forgetting_factor', 0.97)
        assert successful, reason
        assert client.get('forgetting_factor') == pytest.approx(0.97)
        changed = time.monotonic()
        feed(30, 30)
        assert observer.wait_for_messages('mrls_diagnostics', 10, timeout=10.0, since=changed)
        assert labelled(observer.received('mrls_diagnostics')[-1].message)['forgetting'] == \
            pytest.approx(0.97)

        check_refused(client, 'forgetting_factor', [0.0, -0.5, 1.5, float('nan')])
        check_refused(client, 'forgetting', ['sometimes'])
        check_refused(client, 'dead_zone', [-1e-3])
        assert estimator.alive(), harness.outputs()


def test_controller_gains_at_run_time(tmp_path: Path) -> None:
    """PID gains: a larger kp moves valve_command; negative gains and Ts <= 0 are refused."""
    require_scripts('mvc_controller')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        run = PControllerRun(harness, observer)
        controller = run.process
        client = ParameterClient(observer, 'mvc_controller')
        assert observer.wait_for(run.matched, timeout=20.0), harness.outputs()

        def feed(samples: int) -> float:
            """Hold y = 0 rad against r = 0.1 rad; return the last valve command [V]."""
            commands = run.feed(samples)
            assert len(commands) >= samples // 2, harness.outputs()
            return commands[-1]

        kp = client.get('pid.kp')
        u_before = feed(20)
        assert u_before == pytest.approx(5.0 + kp * 0.1, abs=0.05)
        successful, reason = client.set('pid.kp', 20.0)
        assert successful, reason
        assert client.get('pid.kp') == pytest.approx(20.0)
        u_after = feed(20)
        assert u_after == pytest.approx(min(10.0, 5.0 + 20.0 * 0.1), abs=0.05)

        for gain in ('pid.kp', 'pid.ki', 'pid.kd'):
            check_refused(client, gain, [-1.0, float('nan')])
        check_refused(client, 'pid.sample_time', [0.0, -0.01])
        check_refused(client, 'gpc.move_weight', [-1.0])
        check_refused(client, 'law', ['bang_bang'])
        # Still the same law and gains: the command is as before the refused changes.
        assert feed(10) == pytest.approx(u_after, abs=0.05)
        assert controller.alive(), harness.outputs()


def test_joint_sim_parameters_at_run_time(tmp_path: Path) -> None:
    """
    Plant parameters set at run time take effect, bad ones are refused.

    A lower supply pressure set at run time lowers the muscle pressures (plant rebuilt at its
    new centre equilibrium), a permanent load shows on load_torque; Ts <= 0, a non-positive
    timeout, negative inertia are refused.
    """
    from sensor_msgs.msg import FluidPressure
    from std_msgs.msg import Float64

    require_scripts('joint_sim')
    with ProcessHarness(tmp_path) as harness, Observer(harness.domain_id) as observer:
        simulator = harness.start('joint_sim', params={'mode': 'realtime'})
        observer.subscribe('muscle_pressure/agonist', FluidPressure)
        observer.subscribe('load_torque', Float64)
        client = ParameterClient(observer, 'joint_sim')
        assert observer.wait_for_messages('muscle_pressure/agonist', 5, timeout=20.0), \
            harness.outputs()
        before = observer.received('muscle_pressure/agonist')[-1].message.fluid_pressure

        successful, reason = client.set('pam.supply_pressure', 400000.0)
        assert successful, reason
        assert client.get('pam.supply_pressure') == pytest.approx(400000.0)
        changed = time.monotonic()
        assert observer.wait_for_messages('muscle_pressure/agonist', 20, timeout=10.0,
                                          since=changed), harness.outputs()
        after = observer.received('muscle_pressure/agonist')[-1].message.fluid_pressure
        assert after < before - 20000.0, (before, after)

        # A disturbance.* change once made joint_sim exit (uninitialised array parameters).
        successful, reason = client.set('disturbance.permanent_load', 0.5)
        assert successful, reason
        assert client.get('disturbance.permanent_load') == pytest.approx(0.5)
        loaded = time.monotonic()
        assert observer.wait_for_messages('load_torque', 5, timeout=10.0, since=loaded), \
            harness.outputs()
        assert observer.received('load_torque')[-1].message.data == pytest.approx(0.5)

        check_refused(client, 'pam.sample_time', [0.0, -0.01])
        check_refused(client, 'command_timeout', [0.0, -1.0])
        # (0, 3600] s: no FloatingPointRange says an exclusive minimum; the text does.
        timeout = describe(observer, 'joint_sim', ['command_timeout'])['command_timeout']
        assert timeout.additional_constraints == '> 0.0 s and <= 3600.0 s'
        assert not timeout.floating_point_range
        check_refused(client, 'pam.inertia', [-0.03])
        check_refused(client, 'mode', ['turbo'])
        assert simulator.alive(), harness.outputs()


def test_every_node_answers_for_all_its_parameters(ros_context, spin_nodes, tmp_path) -> None:
    """
    A get_parameters request naming every parameter (``ros2 param dump``) gets every value.

    rclpy answers a request that names one unset parameter with no value at all: the
    disturbance arrays and the recorder's ``types`` are declared set (empty).
    """
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters

    from pam_control.controller_node import MvcControllerNode
    from pam_control.estimator_node import MrlsEstimatorNode
    from pam_control.trajectory_node import TrajectoryGeneratorNode
    from pam_identify.bag_recorder_node import BagRecorderNode
    from pam_sim.joint_sim_node import JointSimNode
    from rclpy.parameter import Parameter

    nodes = [JointSimNode(context=ros_context), MrlsEstimatorNode(context=ros_context),
             MvcControllerNode(context=ros_context), TrajectoryGeneratorNode(context=ros_context),
             BagRecorderNode(context=ros_context, parameter_overrides=[
                 Parameter('output', value=str(tmp_path / 'bag'))])]
    client_node = rclpy.create_node('param_dump', context=ros_context)
    spin_nodes(client_node, *nodes)
    for node in nodes:
        name = node.get_name()
        listing = client_node.create_client(ListParameters, f'/{name}/list_parameters')
        getter = client_node.create_client(GetParameters, f'/{name}/get_parameters')
        assert listing.wait_for_service(timeout_sec=10.0) and getter.wait_for_service(10.0)
        names = listing.call(ListParameters.Request(), timeout_sec=10.0).result.names
        values = getter.call(GetParameters.Request(names=names), timeout_sec=10.0).values
        assert len(names) > 5 and len(values) == len(names), (name, len(values), len(names))
        if name == 'joint_sim':
            loads = values[names.index('disturbance.load_times')]
            assert list(loads.double_array_value) == []
        if name == 'bag_recorder':
            assert list(values[names.index('types')].string_array_value) == ['']


@pytest.mark.parametrize('typed, meant', [
    ('mdoe', 'mode'), ('lwa', 'law'), ('la', 'law'), ('laww', 'law'), ('lqw', 'law'),
    ('forgeting', 'forgetting'), ('gpc.horizn', 'gpc.horizon'),
    ('duration_s', 'duration'), ('seed', None), ('xyz', None), ('rate', None),
])
def test_a_misspelt_parameter_name_finds_what_was_meant(typed, meant):
    declared = ['mode', 'law', 'forgetting', 'gpc.horizon', 'gpc.move_weight', 'duration']
    assert near_miss(typed, declared) == meant
