"""
How many times faster than real time the plant cores simulate, beside a naive numpy RK4.

Run: ``python bench/bench_plant.py [--seconds 20] [--repeats 3]``. The input is a PRBS of
±0.2 V around 5 V with 50 ms bits (the identification excitation of DESIGN.md), Ts = 10 ms,
10 RK4 sub-steps (1 kHz). The baseline is the same PAM model written the obvious way: the state
as a numpy array, the right-hand side with numpy operations, ``x + h/2 * k1`` array arithmetic.
Both are run in this process, so the ratio is independent of the machine.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.plant import PamJointParams, PamJointPlant


def prbs(seconds: float, sample_time: float, seed: int = 0) -> np.ndarray:
    """±0.2 V PRBS around 5 V with 50 ms bits."""
    bits = np.random.default_rng(seed).choice([-0.2, 0.2], int(math.ceil(seconds / 0.05)))
    per_bit = int(round(0.05 / sample_time))
    return 5.0 + np.repeat(bits, per_bit)[:int(round(seconds / sample_time))]


class NaiveNumpyPlant:
    """The PAM plant with a numpy state vector and numpy operations (the baseline)."""

    def __init__(self, p: PamJointParams) -> None:
        self.p = p
        self.centre = PamJointPlant(p).centre_pressure
        self.x = np.array([0.0, 0.0, self.centre, self.centre, 0.0])

    def _flow(self, p_up: np.ndarray, p_down: np.ndarray) -> np.ndarray:
        p = self.p
        b, r_lin = p.critical_pressure_ratio, p.linear_pressure_ratio
        psi_c = p.choked_flow_function
        sign = np.where(p_down > p_up, -1.0, 1.0)
        high, low = np.maximum(p_up, p_down), np.minimum(p_up, p_down)
        ratio = low / high
        t = np.clip((ratio - b) / (1.0 - b), 0.0, 1.0)
        psi = np.where(ratio <= b, psi_c, psi_c * np.sqrt(1.0 - t * t))
        t_lin = (r_lin - b) / (1.0 - b)
        psi_lin = psi_c * np.sqrt(1.0 - t_lin ** 2) * (1.0 - ratio) / (1.0 - r_lin)
        return sign * high * np.where(ratio > r_lin, psi_lin, psi)

    def _rhs(self, x: np.ndarray, spool: float) -> np.ndarray:
        p = self.p
        th, w, pressures, z = x[0], x[1], x[2:4], x[4]
        c = p.pulley_radius / p.muscle_length
        eps = p.pre_contraction + np.array([c, -c]) * th
        g = np.maximum(p.tondu_a * (1.0 - p.braid_correction * eps) ** 2 - p.tondu_b, 0.0)
        area0 = math.pi * p.muscle_radius ** 2
        k, a, b = p.braid_correction, p.tondu_a, p.tondu_b
        volume = p.dead_volume + area0 * p.muscle_length * (
            1.0 + a * (1.0 - (1.0 - k * eps) ** 3) / (3.0 * k) - b * eps)
        volume_rate = area0 * p.pulley_radius * g * w * np.array([1.0, -1.0])
        gauge = pressures - p.atmospheric_pressure
        torque = (p.pulley_radius * area0 * (gauge[0] * g[0] - gauge[1] * g[1])
                  - p.pulley_radius * (2 * p.friction_force
                                       + p.friction_pressure_gain * area0 * gauge.sum()) * z
                  - p.viscous_damping * w)
        over = np.abs(th) - p.endstop_angle
        if over > 0:
            torque -= np.sign(th) * max(over * (p.endstop_stiffness
                                                + p.endstop_damping * w * np.sign(th)), 0.0)
        opening = p.valve_area * spool * np.array([1.0, -1.0])
        area_in = np.maximum(opening, 0.0) + p.leak_area_supply
        area_out = np.maximum(-opening, 0.0) + p.leak_area_exhaust
        supply = np.full(2, p.supply_pressure)
        exhaust = np.full(2, p.atmospheric_pressure)
        flow = math.sqrt(p.gas_constant * p.temperature) * (
            area_in * self._flow(supply, pressures) - area_out * self._flow(pressures, exhaust))
        dp = p.polytropic_index / volume * (flow - pressures * volume_rate)
        dz = (w - abs(w) * z) / p.hysteresis_width
        return np.concatenate(([w, torque / p.inertia], dp, [dz]))

    def step(self, voltage: float) -> float:
        p = self.p
        spool = float(np.clip((voltage - p.valve_centre_voltage) / p.valve_half_range, -1, 1))
        h = p.sample_time / p.integration_steps
        x = self.x
        for _ in range(p.integration_steps):
            k1 = self._rhs(x, spool)
            k2 = self._rhs(x + h / 2 * k1, spool)
            k3 = self._rhs(x + h / 2 * k2, spool)
            k4 = self._rhs(x + h * k3, spool)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x[4] = min(max(x[4], -1.0), 1.0)
        self.x = x
        return float(x[0])


def best_time(run, repeats: int) -> float:
    """Shortest wall time of ``repeats`` calls of ``run()`` [s]."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0, help='simulated time [s]')
    parser.add_argument('--repeats', type=int, default=3, help='best of this many runs')
    args = parser.parse_args()
    params = PamJointParams()
    voltages = prbs(args.seconds, params.sample_time)
    results = {}

    def run_pam() -> None:
        plant = PamJointPlant(params, seed=0)
        results['pam'] = [plant.step(v).true_position for v in voltages]

    def run_arx() -> None:
        plant = ArxPlant(ArxPlantParams(noise_std=1e-4), seed=0)
        for v in voltages:
            plant.step(v)

    def run_naive() -> None:
        plant = NaiveNumpyPlant(params)
        results['naive'] = [plant.step(v) for v in voltages]

    rate = params.integration_steps / params.sample_time
    print(f'{args.seconds:g} s simulated, Ts = {params.sample_time * 1e3:g} ms, '
          f'{params.integration_steps} RK4 sub-steps ({rate:g} Hz), best of {args.repeats}')
    t_pam = best_time(run_pam, args.repeats)
    t_arx = best_time(run_arx, args.repeats)
    t_naive = best_time(run_naive, max(1, args.repeats // 3))
    difference = np.max(np.abs(np.array(results['pam']) - np.array(results['naive'])))
    for name, seconds in (('PAM plant (scalar math, this package)', t_pam),
                          ('ARX plant (this package)', t_arx),
                          ('PAM plant, naive numpy RK4 (baseline)', t_naive)):
        print(f'  {name:40s} {seconds:8.3f} s  {args.seconds / seconds:8.1f}x real time  '
              f'{seconds / len(voltages) * 1e6:8.1f} us/step')
    print(f'  speed-up of the PAM plant over the baseline: {t_naive / t_pam:.1f}x '
          f'(same trajectory to {math.degrees(difference):.1e} deg)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
