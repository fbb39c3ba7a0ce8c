"""
Benchmark joint_sim: realtime period statistics and lockstep step rate, beside the plant core.

    python bench/bench_joint_sim_node.py [--seconds 5] [--lockstep-seconds 10]

The plant core's real-time factor (PamJointPlant and ArxPlant stepped in a plain loop) is the
baseline, measured in the same run: the lockstep node cannot step faster than its plant, and the
difference is what rclpy and DDS cost per step.
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np

from pam_sim.ros_common import prepare_ros_environment


def plant_core_rate(plant_kind: str, seconds: float) -> tuple[float, float]:
    """Measure simulated seconds per wall second of the core alone, and wall time per step [s]."""
    from pam_sim.arx_plant import ArxPlant, ArxPlantParams
    from pam_sim.plant import PamJointParams, PamJointPlant

    plant = PamJointPlant(PamJointParams()) if plant_kind == 'pam' else \
        ArxPlant(ArxPlantParams())
    steps = int(round(seconds / plant.sample_time))
    voltages = 5.0 + 0.2 * np.sign(np.sin(np.arange(steps) * 0.2))
    start = time.perf_counter()
    for u in voltages:
        plant.step(float(u))
    wall = time.perf_counter() - start
    return steps * plant.sample_time / wall, wall / steps


def spin_in_thread(executor) -> threading.Thread:
    from rclpy.executors import ExternalShutdownException

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    return thread


def realtime_run(seconds: float) -> dict[str, float]:
    """Measure the period of joint_states seen by a subscriber on its own executor thread."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pam_sim.joint_sim_node import JointSimNode

    context = Context()
    rclpy.init(context=context)
    arrivals: list[float] = []
    stamps: list[int] = []
    sim = JointSimNode(context=context, parameter_overrides=[
        Parameter('command_timeout', value=1e3), Parameter('duration', value=seconds)])
    probe = rclpy.create_node('bench_probe', context=context)

    def on_state(message: JointState) -> None:
        arrivals.append(time.monotonic())
        stamps.append(message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec)

    probe.create_subscription(JointState, 'joint_states', on_state,
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    executors = [SingleThreadedExecutor(context=context) for _ in range(2)]
    executors[0].add_node(sim)
    executors[1].add_node(probe)
    threads = [spin_in_thread(e) for e in executors]
    deadline = time.monotonic() + seconds + 10.0
    while not sim.finished and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.1)
    for executor, thread in zip(executors, threads):
        executor.shutdown(timeout_sec=5.0)
        thread.join(timeout=10.0)
    ts = sim.plant.sample_time
    counters = dict(sim.counters)
    sim.destroy_node()
    probe.destroy_node()
    rclpy.shutdown(context=context)
    periods = np.diff(arrivals[10:])                     # skip discovery
    gaps = np.diff(stamps[10:]) / 1e9
    return {'ts': ts, 'samples': len(arrivals), 'mean': periods.mean(),
            'std': periods.std(), 'p99': np.percentile(periods, 99), 'max': periods.max(),
            'missed': int(np.sum(np.round(gaps / ts) - 1)), 'late_ticks': counters['late_ticks']}


def lockstep_run(seconds: float) -> dict[str, float]:
    """Measure steps per second of joint_sim in lockstep against an in-process responder."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pam_sim.joint_sim_node import JointSimNode

    context = Context()
    rclpy.init(context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    sim = JointSimNode(context=context, parameter_overrides=[
        Parameter('mode', value='lockstep'), Parameter('duration', value=seconds)])
    responder = rclpy.create_node('bench_responder', context=context)
    command = responder.create_publisher(Float64, 'valve_command', qos)
    answer = Float64()

    def on_state(message: JointState) -> None:
        answer.data = 5.0 + 0.2 * (1.0 if (message.header.stamp.nanosec // 50_000_000) % 2
                                   else -1.0)
        command.publish(answer)

    responder.create_subscription(JointState, 'joint_states', on_state, qos)
    # Not rclpy.experimental.EventsExecutor: with joint_sim's steady-clock timers it never
    # fired them here and then ignored SIGTERM at 100 % CPU (RUNTIME.md saw it hang too).
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    executor.add_node(responder)
    thread = spin_in_thread(executor)
    start_deadline = time.monotonic() + 30.0
    while not sim.counters['steps'] and time.monotonic() < start_deadline:
        time.sleep(0.001)
    start_steps, start = sim.counters['steps'], time.perf_counter()
    deadline = time.monotonic() + 20.0 * seconds + 30.0
    while not sim.finished and time.monotonic() < deadline:
        time.sleep(0.01)
    wall = time.perf_counter() - start
    steps = sim.counters['steps'] - start_steps
    ts = sim.plant.sample_time
    timeouts = sim.counters['lockstep_timeouts']
    executor.shutdown(timeout_sec=5.0)
    thread.join(timeout=10.0)
    sim.destroy_node()
    responder.destroy_node()
    rclpy.shutdown(context=context)
    return {'steps': steps, 'rate': steps / wall, 'rtf': steps * ts / wall,
            'per_step': wall / steps, 'timeouts': timeouts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='realtime run [s]')
    parser.add_argument('--lockstep-seconds', type=float, default=10.0,
                        help='simulated time of each lockstep run [s]')
    options = parser.parse_args()
    prepare_ros_environment(isolate_domain=True)

    print('plant core alone (baseline, same run):')
    for kind in ('pam', 'arx'):
        rtf, per_step = plant_core_rate(kind, 20.0)
        print(f'  {kind}: {rtf:8.1f} x real time, {per_step * 1e6:7.1f} us per 10 ms step')
    pam_per_step = plant_core_rate('pam', 5.0)[1]

    result = realtime_run(options.seconds)
    print(f'realtime node, Ts {result["ts"] * 1e3:.1f} ms, {result["samples"]} samples: '
          f'period mean {result["mean"] * 1e3:.3f} ms, std {result["std"] * 1e3:.3f} ms, '
          f'p99 {result["p99"] * 1e3:.3f} ms, max {result["max"] * 1e3:.3f} ms; missed '
          f'periods {result["missed"]}, late ticks {result["late_ticks"]}')

    result = lockstep_run(options.lockstep_seconds)
    overhead = result['per_step'] - pam_per_step
    print(f'lockstep node (SingleThreadedExecutor, trivial responder in process): '
          f'{result["rate"]:.0f} steps/s = {result["rtf"]:.1f} x real time, '
          f'{result["per_step"] * 1e3:.3f} ms per step of which plant '
          f'{pam_per_step * 1e3:.3f} ms, ROS {overhead * 1e3:.3f} ms; '
          f'lockstep timeouts {result["timeouts"]}')


if __name__ == '__main__':
    main()
