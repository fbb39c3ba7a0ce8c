"""
Tune the PID baseline on the simulated PAM joint, and print it beside adaptive GPC.

Run: ``python bench/tune_pid.py`` (≈ 1 min of CPU; ``--no-tune`` only measures). The
ROS-free core loop of ``test/test_closed_loop_core.py`` (``pam_control.core_loop``:
``PamJointPlant`` seed 0 → ``law.compute`` with a 30-sample preview), the same three runs
as the issue-4 targets: the ladder 0→10→20→30° (steps at 5, 10, 15 s), a sine of 20° at
0.5 Hz, a 1.2 N·m load step at 5 s while holding 10°.

Procedure (the one that gave ``PidConfig``'s defaults):

1. Feedback gains: Nelder–Mead over log kp, log ki, log kd and log Tf (derivative filter), for
   derivative on the error and on the measurement, started at DESIGN.md's gains (0.015 V/°,
   0.005 V/(°·s), 0.0005 V·s/°, Tf = 20 ms). Cost: the ladder and load-step figures, each over
   its issue-4 target, summed: worst overshoot / 2 % + worst 2 % settling / 0.8 s + worst
   steady-state error / 0.05° + load recovery / 0.6 s + load peak / 5°; a step that never
   settles counts 5 s, a load that is never recovered 10 s.
2. Velocity feed-forward: a scan of kff on the sine RMS error with those gains (the ladder and
   the hold do not see it: a reference step is above ``feedforward_step_threshold``).

Prints the DESIGN-gain PID, the tuned PID and GPC (least squares on a 20 s PRBS, then MRLS), all
measured in this run. ``PidConfig``'s defaults are step 1's result for the derivative on the
measurement (cost 6.96 against 8.31 on the error) rounded to kp 1.05, ki 0.28, kd 0.075,
Tf 14 ms, and kff 0.19 V·s/rad; a coarse grid (kp 0.6–1.6, ki 0.15–0.9, kd 0.03–0.12, both
placements) found nothing better.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

import numpy as np
from scipy.optimize import minimize

from pam_control.core_loop import (hold, identify_integrator_model, ladder, run_core_loop,
                                   sine, worst_step)
from pam_control.pid import PidConfig
from pam_identify.arx import ArxModel
from pam_sim.disturbances import LoadEvent

LOAD = LoadEvent(time=5.0, torque=1.2)
DESIGN_GAINS = {'kp': math.degrees(0.015), 'ki': math.degrees(0.005),
                'kd': math.degrees(0.0005), 'derivative_filter': 0.02,
                'velocity_feedforward': 0.0, 'derivative_on_measurement': False}


def figures(law: str, fields: dict[str, Any], model: ArxModel | None = None,
            runs: tuple[str, ...] = ('ladder', 'sine', 'load')) -> dict[str, float]:
    """Compute the issue-4 figures [%, s, deg] of ``law`` with ``fields`` (inf: never)."""
    def metrics(reference: Any, duration: float, load: LoadEvent | None = None) -> Any:
        return run_core_loop(law, model, reference, duration, adaptive=model is not None,
                             load=load, law_fields=fields).metrics
    out: dict[str, float] = {}
    if 'ladder' in runs:
        out['overshoot'], out['settling'], out['steady'] = worst_step(metrics(ladder, 20.0))
    if 'sine' in runs:
        out['sine_rms'] = math.degrees(metrics(sine, 20.0).rms_error)
    if 'load' in runs:
        event = metrics(hold, 10.0, LOAD).disturbances[0]
        out['load_peak'] = math.degrees(event.peak_error)
        out['recovery'] = math.inf if event.recovery_time is None else event.recovery_time
    return out


def cost(fig: dict[str, float]) -> float:
    """Step 1's cost: ladder and load figures over their targets."""
    return (fig['overshoot'] / 2.0 + min(fig['settling'], 5.0) / 0.8 + fig['steady'] / 0.05
            + min(fig['recovery'], 10.0) / 0.6 + fig['load_peak'] / 5.0)


def pid(**fields: Any) -> tuple[str, dict[str, Any]]:
    """Make the PID with ``fields``, everything else as ``DESIGN_GAINS`` for ``figures``."""
    return 'pid', {**DESIGN_GAINS, **fields}


def tune_feedback(on_measurement: bool, evaluations: int) -> tuple[dict[str, Any], float]:
    """Step 1 for one derivative placement: the best gains and their cost."""
    names = ('kp', 'ki', 'kd', 'derivative_filter')
    start = np.log([DESIGN_GAINS[n] for n in names])

    def objective(x: np.ndarray) -> float:
        gains = dict(zip(names, np.exp(x)), derivative_on_measurement=on_measurement)
        try:
            return cost(figures(*pid(**gains), runs=('ladder', 'load')))
        except ValueError:          # a gain outside PidConfig's range
            return 1e6
    result = minimize(objective, start, method='Nelder-Mead',
                      options={'maxfev': evaluations, 'xatol': 0.005, 'fatol': 0.001,
                               'initial_simplex': start + np.vstack((np.zeros(4),
                                                                     0.5 * np.eye(4)))})
    return dict(zip(names, np.exp(result.x)), derivative_on_measurement=on_measurement), \
        float(result.fun)


def tune_feedforward(gains: dict[str, Any]) -> float:
    """Step 2: kff [V s/rad] with the least sine RMS error on a 0.01 V s/rad grid."""
    grid = np.round(np.arange(0.0, 0.301, 0.01), 3)
    rms = [figures(*pid(**gains, velocity_feedforward=float(k)), runs=('sine',))['sine_rms']
           for k in grid]
    return float(grid[int(np.argmin(rms))])


def row(name: str, fig: dict[str, float]) -> str:
    """One line of the table."""
    return (f'| {name} | {fig["overshoot"]:.2f} | {fig["settling"]:.2f} | {fig["steady"]:.3f} '
            f'| {fig["sine_rms"]:.2f} | {fig["load_peak"]:.2f} | {fig["recovery"]:.2f} |')


def main() -> None:
    """Tune (or, with --no-tune, only measure the current defaults) and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--evaluations', type=int, default=200,
                        help='Nelder-Mead cost evaluations per derivative placement')
    parser.add_argument('--no-tune', action='store_true',
                        help='only measure DESIGN gains, PidConfig() and GPC')
    args = parser.parse_args()
    print('| law | overshoot [%] | settling [s] | s.s. error [deg] | sine RMS [deg] '
          '| load peak [deg] | recovery [s] |')
    print('|---|---|---|---|---|---|---|')
    print(row('pid, DESIGN gains', figures(*pid())), flush=True)
    if not args.no_tune:
        tuned = [tune_feedback(on, args.evaluations) for on in (False, True)]
        gains, best = min(tuned, key=lambda pair: pair[1])
        for candidate, value in tuned:
            place = 'measurement' if candidate['derivative_on_measurement'] else 'error'
            print(f'step 1, derivative on {place}: cost {value:.2f} at '
                  + ', '.join(f'{k}={v:.4g}' for k, v in candidate.items()), flush=True)
        kff = tune_feedforward(gains)
        print(f'step 2: velocity_feedforward={kff}', flush=True)
        print(row('pid, tuned here', figures(*pid(**gains, velocity_feedforward=kff))))
    defaults = {f.name: getattr(PidConfig(), f.name) for f in dataclasses.fields(PidConfig)}
    print(row('pid, PidConfig()', figures('pid', {})), f'  ({defaults})')
    print(row('gpc, adaptive', figures('gpc', {}, identify_integrator_model())))


if __name__ == '__main__':
    main()
