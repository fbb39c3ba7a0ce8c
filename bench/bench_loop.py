"""
Lockstep loop speed: the four nodes in one process beside the plain-Python core loop.

Run: ``source scripts/env.sh && python bench/bench_loop.py [--duration 10] [--repeats 3]``.

Measured in the same run, on the same scenario (the paper's ladder, GPC on the integrator model
identified by least squares from a PRBS run of the same plant):

* ``core``: ``PamJointPlant.step`` + ``MrlsEstimator.update`` + ``ControlLaw.compute`` + the
  trajectory, a plain Python loop with no ROS (the baseline: what the algorithms cost);
* ``4 nodes, events`` / ``4 nodes, single``: ``joint_sim`` (lockstep, publishing /clock),
  ``mrls_estimator``, ``mvc_controller`` and ``trajectory_generator`` as nodes of one process
  on rclpy's ``EventsExecutor`` / ``SingleThreadedExecutor`` (issue 4's goal: >= 20x real time);
* ``4 nodes, events, decimated``: the same with the topics no node of the loop reads published
  on every ``--decimation``-th sample only (``joint_sim`` ``auxiliary_decimation``: pressures
  and load torque; ``diagnostics_decimation`` of estimator and controller);
* ``experiment``: the same plus the metrics logger and the bag recorder, as ``pam_experiment``
  runs it (every topic every sample).

The executor is rclpy's ``EventsExecutor`` wherever the run must be deterministic (the
``SingleThreadedExecutor`` is shown for comparison: slower, and its callback order can vary).

Figures: simulated seconds per wall second (real-time factor) and wall milliseconds per 10 ms
step, and the same per CPU second of this process (robust to other processes' load), the
median of ``--repeats`` runs; then what ROS adds to the core in the four-node loop (publish,
take and dispatch of about eight messages a step, and the nodes' own code around the core).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _identified_model(seconds: float):
    from pam_control.trajectory import PrbsExcitation, TrajectoryConfig
    from pam_identify.identification import identify
    from pam_sim.plant import PamJointParams, PamJointPlant

    plant = PamJointPlant(PamJointParams(), seed=1)
    excitation = PrbsExcitation(TrajectoryConfig(mode='prbs'))
    measurement = plant.reset()
    u, y = [], []
    for _ in range(int(round(seconds / plant.sample_time))):
        voltage = float(excitation.voltage(measurement.time))
        u.append(voltage - 5.0)
        measurement = plant.step(voltage)
        y.append(measurement.position)
    # y[k] is the sample after u[k]: shift so that u(k) is held over [t_k, t_k+1)
    u_arr, y_arr = np.array(u[:-1]), np.array(y[:-1])
    y_arr = np.concatenate(([0.0], y_arr[:-1]))
    return identify('ls', u_arr, y_arr, na=3, nb=3, integrator=True).model


def core_loop(scenario, model) -> tuple[float, float]:
    """Wall and CPU seconds of the plain-Python loop over ``scenario`` (no ROS)."""
    from pam_control.laws import make_law
    from pam_control.mrls import MrlsConfig, MrlsEstimator
    from pam_control.trajectory import make_trajectory, preview_times
    from pam_sim.plant import PamJointParams, PamJointPlant

    plant = PamJointPlant(PamJointParams(), scenario.schedule, seed=scenario.seed)
    estimator = MrlsEstimator(model, MrlsConfig())
    law = make_law('gpc')
    trajectory = make_trajectory(scenario.trajectory)
    steps = int(round(scenario.duration / plant.sample_time))
    started, cpu_started = time.perf_counter(), time.process_time()
    measurement = plant.reset()
    voltage = 5.0
    for k in range(steps):
        if k:
            estimator.update(measurement.position, voltage)
        reference = trajectory.position(preview_times(measurement.time, 0.01, 50))
        voltage = law.compute(measurement.position, reference, estimator.model)
        measurement = plant.step(voltage)
    return time.perf_counter() - started, time.process_time() - cpu_started


def ros_loop(scenario, model, executor: str, full: bool,
             decimation: int = 1) -> tuple[float, float]:
    """
    Wall and CPU seconds of the node loop (``full``: with logger and bag).

    ``decimation``: the pressures, load torque and both diagnostics topics every n-th sample.
    """
    from pam_control.experiment import run_scenario

    if decimation > 1:
        scenario = replace(scenario, estimator={**scenario.estimator,
                                                'diagnostics_decimation': decimation})
    with tempfile.TemporaryDirectory() as folder:
        result = run_scenario(
            scenario, 'gpc', model=model, executor=executor, record_bag=full, log=full,
            output_dir=Path(folder),
            controller_overrides={'diagnostics_decimation': decimation} if decimation > 1
            else None,
            simulator_overrides={'auxiliary_decimation': decimation} if decimation > 1
            else None)
    return result.wall_seconds, result.cpu_seconds


CORE = 'core (plain Python, no ROS)'
EVENTS = '4 nodes, EventsExecutor'


def main() -> int:
    """Run every case and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--decimation', type=int, default=10,
                        help='n of the decimated case (pressures, load, diagnostics)')
    args = parser.parse_args()

    from pam_control.scenario import find_scenario
    from pam_sim.ros_common import prepare_ros_environment

    prepare_ros_environment(isolate_domain=True)
    scenario = replace(find_scenario('ladder'), duration=args.duration)
    model = _identified_model(20.0)
    steps = int(round(args.duration / 0.01))
    cases = {
        CORE: lambda: core_loop(scenario, model),
        EVENTS: lambda: ros_loop(scenario, model, 'events', False),
        f'4 nodes, events, decimated {args.decimation}': lambda: ros_loop(
            scenario, model, 'events', False, args.decimation),
        '4 nodes, SingleThreadedExecutor': lambda: ros_loop(scenario, model, 'single', False),
        'experiment (4 nodes + logger + bag)': lambda: ros_loop(scenario, model, 'events', True),
    }
    print(f'lockstep loop, ladder scenario, {args.duration:g} s simulated = {steps} steps, '
          f'median of {args.repeats}; load average %.2f %.2f %.2f' % os.getloadavg())
    print(f'{"case":40s} {"x real time":>12s} {"ms/step":>9s} {"x (CPU)":>9s} '
          f'{"CPU ms/step":>12s}')
    medians = {}
    for name, case in cases.items():
        runs = [case() for _ in range(args.repeats)]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        medians[name] = wall, cpu
        print(f'{name:40s} {args.duration / wall:12.1f} {1e3 * wall / steps:9.3f} '
              f'{args.duration / cpu:9.1f} {1e3 * cpu / steps:12.3f}', flush=True)
    (core_wall, core_cpu), (ros_wall, ros_cpu) = (medians[CORE], medians[EVENTS])
    print(f'ROS share of the four-node step ({EVENTS} - core): '
          f'{1e3 * (ros_wall - core_wall) / steps:.3f} ms wall, '
          f'{1e3 * (ros_cpu - core_cpu) / steps:.3f} ms CPU')
    print('x (CPU): simulated time per CPU second of this process, less sensitive to the load '
          'of other processes than wall time')
    print('load average at the end: %.2f %.2f %.2f' % os.getloadavg())
    print('goal (issue 4): the four-node loop >= 20x real time')
    return 0


if __name__ == '__main__':
    sys.exit(main())
