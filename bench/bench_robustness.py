"""
Robustness of the default self-tuning law (adaptive GPC) beside the PID baseline (issue 4).

Run: ``source scripts/env.sh && python bench/bench_robustness.py [--seeds 20] [--quick]
[--nominal-model]``; prints a Markdown report (``docs/robustness.md`` holds one full run).

The ROS-free core loop (``pam_control.core_loop``: plant.step → MRLS update → law.compute, the
same loop as ``test/test_closed_loop_core.py``), figures by ``pam_control.metrics`` (the same
as ``pam_experiment``'s ``metrics.json``). For every seed and plant: a 40 s PRBS run of that
plant (5 ± 0.2 V, 60 ms bits) and least squares of the integrator-constrained 3rd-order model
(DESIGN.md), which seeds the estimator; then, with both laws at their defaults, the ladder
0→10→20→30° (20 s), the sine 20° at 0.5 Hz (20 s), a 1.2 N·m load step at 5 s while holding 10°
(10 s) and, on the nominal plant, the sine with the inertia doubling at 10 s, adaptive beside the
same GPC on the fixed identified model, with metrics.py's sustained-oscillation figure (the RMS
error over the last 2 s above 3 recovery bands, not decaying, not an offset: the loop has lost
its stability and limit-cycles, bounded) and the frequency of that oscillation.
Every figure is computed on the encoder's reading (what the controller sees) and on the
simulated joint's true angle. ``--nominal-model`` seeds every varied plant with the model
identified on the nominal plant instead (model mismatch). The paper's MVC (with its refusal to
cancel a bad zero, and taken literally) runs on seed 0 of the nominal plant.

Targets (issue 4): ladder overshoot ≤ 2 %, 2 % settling ≤ 0.8 s, steady-state error ≤ 0.05°;
sine RMS ≤ 1°; load step back within 0.5° in ≤ 0.6 s; × 1.5 on the varied plants.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from pam_control.core_loop import (CoreRun, hold, identify_integrator_model, ladder,
                                   run_core_loop, sine, worst_step)
from pam_control.gpc import GpcConfig
from pam_control.metrics import TrackingMetrics
from pam_control.mvc import MvcConfig, cancellation_problem
from pam_control.pid import PidConfig
from pam_identify.arx import ArxModel
from pam_identify.least_squares import fit_least_squares_auto_delay
from pam_identify.objective import ModelStructure
from pam_sim.disturbances import LoadEvent, ParameterChange
from pam_sim.plant import PamJointParams, PamJointPlant

LOAD = LoadEvent(time=5.0, torque=1.2)
CHANGE_TIME = 10.0        # s, the inertia doubles
#: (figure, unit, digits, nominal target)
FIGURES = (('overshoot', '%', 1, 2.0), ('settling', 's', 2, 0.8), ('s.s. error', '°', 4, 0.05),
           ('sine RMS', '°', 2, 1.0), ('load recovery', 's', 2, 0.6))
VARIED_FACTOR = 1.5
TOLERANCE = 1e-9          # times on the 10 ms grid carry float noise (1.2000000000000010 s)
NOMINAL = PamJointParams()


def _scaled(label: str, **factors: float) -> tuple[str, PamJointParams]:
    """
    Build a plant: ``inertia``, ``leaks`` (both centre leaks), ``friction`` (f0, h) scaled.

    ``supply`` sets the absolute supply pressure [Pa].
    """
    changes: dict[str, float] = {}
    for name, factor in factors.items():
        if name == 'inertia':
            changes['inertia'] = NOMINAL.inertia * factor
        elif name == 'leaks':
            changes['leak_area_supply'] = NOMINAL.leak_area_supply * factor
            changes['leak_area_exhaust'] = NOMINAL.leak_area_exhaust * factor
        elif name == 'friction':
            changes['friction_force'] = NOMINAL.friction_force * factor
            changes['friction_pressure_gain'] = NOMINAL.friction_pressure_gain * factor
        else:
            changes['supply_pressure'] = factor
    return label, replace(NOMINAL, **changes)


PLANTS = (
    _scaled('inertia −30 %', inertia=0.7), _scaled('inertia +30 %', inertia=1.3),
    _scaled('leaks −30 %', leaks=0.7), _scaled('leaks +30 %', leaks=1.3),
    _scaled('friction −30 %', friction=0.7), _scaled('friction +30 %', friction=1.3),
    _scaled('supply 4 bar', supply=4e5), _scaled('supply 5 bar', supply=5e5),
    _scaled('J +30 %, leaks −30 %, friction +30 %, 4 bar', inertia=1.3, leaks=0.7,
            friction=1.3, supply=4e5),
    _scaled('J −30 %, leaks +30 %, friction −30 %, 6 bar', inertia=0.7, leaks=1.3,
            friction=0.7, supply=6e5),
    _scaled('J +30 %, leaks +30 %, friction +30 %, 5 bar', inertia=1.3, leaks=1.3,
            friction=1.3, supply=5e5),
)


@dataclass
class Figures:
    """The five target figures of one law on one plant and seed (inf: never settled)."""

    values: tuple[float, float, float, float, float]        # on the encoder's reading
    true_values: tuple[float, float, float, float, float]   # on the joint's true angle
    diverged: int           # runs of the three that diverged (metrics.py's criterion)
    nonfinite: int          # non-finite samples over the three runs
    resets: int             # estimator resets (adaptive runs)


def _five(ladder_metrics: TrackingMetrics, sine_metrics: TrackingMetrics,
          load_metrics: TrackingMetrics) -> tuple[float, float, float, float, float]:
    """Worst step's overshoot, settling, s.s. error; sine RMS [°]; load recovery (inf: never)."""
    overshoot, settling, steady = worst_step(ladder_metrics)
    event = load_metrics.disturbances[0]
    recovery = event.recovery_time if event.recovery_time is not None else math.inf
    return overshoot, settling, steady, math.degrees(sine_metrics.rms_error), recovery


def _resets(*runs: CoreRun) -> int:
    return sum(r.estimator.diagnostics.resets for r in runs if r.estimator is not None)


def measure(law: str, model: ArxModel | None, params: PamJointParams, seed: int) -> Figures:
    """Ladder, sine and load step with ``law`` (adaptive when model-based)."""
    adaptive = model is not None
    runs = [run_core_loop(law, model, ladder, 20.0, adaptive, params=params, seed=seed),
            run_core_loop(law, model, sine, 20.0, adaptive, params=params, seed=seed),
            run_core_loop(law, model, hold, 10.0, adaptive, LOAD, params=params, seed=seed)]
    return Figures(_five(*(r.metrics for r in runs)), _five(*(r.true_metrics for r in runs)),
                   sum(r.metrics.diverged for r in runs),
                   sum(r.metrics.nonfinite_samples for r in runs), _resets(*runs))


def rms_after(run: CoreRun, start: float) -> float:
    """RMS tracking error [°] from ``start`` [s] on."""
    n = len(run.angle)
    t = np.arange(n) * NOMINAL.sample_time
    error = run.angle - sine(t)
    return math.degrees(float(np.sqrt(np.mean(error[t >= start] ** 2))))


def max_after(run: CoreRun, start: float) -> float:
    """Largest |tracking error| [°] from ``start`` [s] on."""
    t = np.arange(len(run.angle)) * NOMINAL.sample_time
    return math.degrees(float(np.max(np.abs(run.angle - sine(t))[t >= start])))


def oscillation_frequency(run: CoreRun, window: float = 4.0) -> float:
    """Frequency [Hz] of the largest spectral line of the error over the last ``window`` s."""
    t = np.arange(len(run.angle)) * NOMINAL.sample_time
    error = (run.angle - sine(t))[t >= t[-1] - window]
    spectrum = np.abs(np.fft.rfft((error - error.mean()) * np.hanning(len(error))))
    return float(np.fft.rfftfreq(len(error), NOMINAL.sample_time)[np.argmax(spectrum)])


def payload(model: ArxModel, seed: int) -> tuple[CoreRun, CoreRun]:
    """Sine with the inertia doubling at 10 s: adaptive GPC and GPC on the fixed model."""
    change = (ParameterChange(CHANGE_TIME, 'inertia', 2.0 * NOMINAL.inertia),)
    return tuple(run_core_loop('gpc', model, sine, 20.0, adaptive, seed=seed, changes=change)
                 for adaptive in (True, False))


def arx22_model(seed: int = 0, prbs_seed: int = 100) -> ArxModel:
    """Fit the paper's ARX(2,2) by least squares on the same PRBS run (delay 0..7)."""
    plant = PamJointPlant(NOMINAL, seed=seed)
    rng = np.random.default_rng(prbs_seed)
    n = int(20.0 / NOMINAL.sample_time)
    u = np.repeat(rng.choice([-0.2, 0.2], n // 5 + 1), 5)[:n]
    y = np.zeros(n)
    y[0] = plant.reset().position
    for k in range(n - 1):
        y[k + 1] = plant.step(5.0 + u[k]).position
    return fit_least_squares_auto_delay(u, y, ModelStructure(na=2, nb=2), max_delay=7).model


def fmt(value: float, digits: int) -> str:
    return 'never' if not math.isfinite(value) else f'{value:.{digits}f}'


def brief(figures: Figures) -> str:
    """Format the five reading figures with their units, for the progress lines."""
    return ', '.join(f'{fmt(value, digits)} {unit}'
                     for value, (_, unit, digits, _) in zip(figures.values, FIGURES))


def meets(value: float, limit: float) -> bool:
    return value <= limit + TOLERANCE


def seed_table(gpc: Sequence[Figures], pid: Sequence[Figures], true_angle: bool = False
               ) -> list[str]:
    """One row per figure over the seeds: on the reading, or with ``true_angle`` on the truth."""
    n = len(gpc)
    lines = ['| figure | target | GPC median | GPC worst | PID median | PID worst | '
             'GPC meets target (seeds) | GPC better than PID (seeds) |',
             '|---|---|---|---|---|---|---|---|']
    for i, (name, unit, digits, limit) in enumerate(FIGURES):
        g = [(f.true_values if true_angle else f.values)[i] for f in gpc]
        p = [(f.true_values if true_angle else f.values)[i] for f in pid]
        met = sum(meets(v, limit) for v in g)
        better = sum(a < b for a, b in zip(g, p))
        lines.append(
            f'| {name} | ≤ {limit:g} {unit} | {fmt(statistics.median(g), digits)} | '
            f'{fmt(max(g), digits)} | {fmt(statistics.median(p), digits)} | '
            f'{fmt(max(p), digits)} | {met}/{n} {"✓" if met == n else "✗"} | '
            f'{better}/{n} {"✓" if better == n else "✗"} |')
    return lines


def plant_table(rows: Sequence[tuple[str, Figures, Figures]]) -> list[str]:
    head = ' | '.join(f'{name} [{unit}] GPC / PID' for name, unit, _, _ in FIGURES)
    limits = ', '.join(f'{name} ≤ {limit * VARIED_FACTOR:g} {unit}'
                       for name, unit, _, limit in FIGURES)
    lines = [f'Targets × {VARIED_FACTOR:g}: {limits}. Each cell: GPC (✓/✗ against the target) '
             '/ PID; "<" when GPC beats PID.', '',
             f'| plant | {head} | GPC meets | GPC < PID | diverged GPC / PID |',
             '|---|' + '---|' * (len(FIGURES) + 3)]
    for label, g, p in rows:
        cells = []
        met = better = 0
        for i, (_, _, digits, limit) in enumerate(FIGURES):
            ok = meets(g.values[i], limit * VARIED_FACTOR)
            beats = g.values[i] < p.values[i]
            met += ok
            better += beats
            cells.append(f'{fmt(g.values[i], digits)} {"✓" if ok else "✗"} '
                         f'{"<" if beats else "≥"} {fmt(p.values[i], digits)}')
        lines.append(f'| {label} | {" | ".join(cells)} | {met}/{len(FIGURES)} | '
                     f'{better}/{len(FIGURES)} | {g.diverged} / {p.diverged} |')
    return lines


def mvc_rows(model: ArxModel, model22: ArxModel) -> list[str]:
    """Run the paper's MVC on seed 0: with its refusal (fallback GPC) and taken literally."""
    lines = ['| law | model | zero check of the initial model | run | RMS [°] | max [°] | '
             'rails | fallback | diverged |', '|---|---|---|---|---|---|---|---|---|']
    jobs: list[tuple[str, str, ArxModel, bool]] = [
        ('mvc (refuses)', 'integrator 3rd order', model, False),
        ('mvc literal', 'integrator 3rd order', model, True),
        ('mvc (refuses)', 'ARX(2,2), least squares', model22, False),
        ('mvc literal', 'ARX(2,2), least squares', model22, True)]
    runs: tuple[tuple[str, Callable[[np.ndarray], np.ndarray], float, LoadEvent | None], ...] = (
        ('ladder', ladder, 20.0, None), ('sine', sine, 20.0, None), ('load', hold, 10.0, LOAD))
    for label, name, m, strict in jobs:
        problem = cancellation_problem(m, MvcConfig()) or 'B may be cancelled'
        for run_name, reference, duration, load in runs:
            r = run_core_loop('mvc', m, reference, duration, True, load,
                              law_fields={'mvc_strict': strict})
            mm = r.metrics
            diverged = (f'yes, at {mm.divergence_time:.2f} s' if mm.diverged else 'no')
            lines.append(f'| {label} | {name} | {problem} | {run_name} | '
                         f'{math.degrees(mm.rms_error):.2f} | {math.degrees(mm.max_error):.2f} | '
                         f'{mm.saturation_fraction:.0%} | {r.fallback_fraction:.0%} | '
                         f'{diverged} |')
    return lines


def _commit() -> str:
    try:
        return subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                              text=True, check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'


def _defaults(config: object) -> str:
    return ', '.join(f'{f.name} = {getattr(config, f.name):g}'
                     for f in dataclasses.fields(config)
                     if isinstance(getattr(config, f.name), (int, float))
                     and not isinstance(getattr(config, f.name), bool))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=20, help='seeds of the nominal plant')
    parser.add_argument('--quick', action='store_true',
                        help='3 seeds, 4 varied plants, no MVC rows')
    parser.add_argument('--nominal-model', action='store_true',
                        help='seed the varied plants with the nominal plant\'s model')
    args = parser.parse_args(argv)
    seeds = range(3 if args.quick else args.seeds)
    plants = PLANTS[:4] if args.quick else PLANTS
    started = time.perf_counter()

    def progress(text: str) -> None:
        print(f'[{time.perf_counter() - started:6.0f} s] {text}', file=sys.stderr, flush=True)

    gpc, pid, adaptive, fixed = [], [], [], []
    for seed in seeds:
        model = identify_integrator_model(seed=seed, prbs_seed=100 + seed)
        gpc.append(measure('gpc', model, NOMINAL, seed))
        pid.append(measure('pid', None, NOMINAL, seed))
        adaptive_run, fixed_run = payload(model, seed)
        adaptive.append(adaptive_run)
        fixed.append(fixed_run)
        progress(f'seed {seed}: gpc {brief(gpc[-1])}; pid {brief(pid[-1])}')
    nominal_model = identify_integrator_model(seed=0, prbs_seed=100)
    plant_rows = []
    for label, params in plants:
        model = (nominal_model if args.nominal_model
                 else identify_integrator_model(params, seed=0, prbs_seed=100))
        plant_rows.append((label, measure('gpc', model, params, 0),
                           measure('pid', None, params, 0)))
        progress(f'{label}: gpc {brief(plant_rows[-1][1])}; pid {brief(plant_rows[-1][2])}')

    n = len(gpc)
    out = [f'## Nominal plant, {n} seeds (plant noise and PRBS)', '',
           'Figures on the encoder\'s reading (0.1° counts with 0.02° noise: what the '
           'controller and a real joint\'s logs see):', '']
    out += seed_table(gpc, pid)
    out += ['', 'The same runs, figures on the simulated joint\'s true angle (its state, '
            'without the encoder):', '']
    out += seed_table(gpc, pid, true_angle=True)
    out += ['', f'Divergence (|error| > 0.5 rad or a non-finite sample, metrics.py) over the '
            f'{3 * n} runs of each law: GPC {sum(f.diverged for f in gpc)}, PID '
            f'{sum(f.diverged for f in pid)}; non-finite samples: GPC '
            f'{sum(f.nonfinite for f in gpc)}, PID {sum(f.nonfinite for f in pid)}; estimator '
            f'resets: {sum(f.resets for f in gpc)}.', '',
            f'## Inertia doubles at {CHANGE_TIME:g} s (sine 20° at 0.5 Hz), {n} seeds', '',
            '| GPC | RMS after the change [°] median / worst | max error after it [°] worst | '
            'RMS over the last 2 s [°] median / worst | sustained oscillation | its frequency '
            '[Hz] | diverged |', '|---|---|---|---|---|---|---|']
    for label, group in (('adaptive', adaptive), ('fixed identified model', fixed)):
        after = [rms_after(r, CHANGE_TIME) for r in group]
        worst = max(max_after(r, CHANGE_TIME) for r in group)
        events = [r.metrics.disturbances[0] for r in group]
        final = [math.degrees(e.final_rms_error) for e in events]
        frequencies = [oscillation_frequency(r) for r, e in zip(group, events)
                       if e.sustained_oscillation]
        band = (f'{min(frequencies):.2f} … {max(frequencies):.2f}' if frequencies else '—')
        out.append(f'| {label} | {statistics.median(after):.2f} / {max(after):.2f} | '
                   f'{worst:.2f} | {statistics.median(final):.2f} / {max(final):.2f} | '
                   f'{len(frequencies)}/{n} | {band} | '
                   f'{sum(r.metrics.diverged for r in group)}/{n} |')
    ratios = [rms_after(f, CHANGE_TIME) / max(rms_after(a, CHANGE_TIME), 1e-9)
              for a, f in zip(adaptive, fixed)]
    out += ['', f'Fixed / adaptive RMS after the change: {min(ratios):.1f}× … {max(ratios):.1f}×.',
            '', f'## Varied plants ({len(plants)} combinations, seed 0)', '']
    out += plant_table(plant_rows)
    true_met = sum(meets(g.true_values[i], limit * VARIED_FACTOR) for _, g, _ in plant_rows
                   for i, (_, _, _, limit) in enumerate(FIGURES))
    true_better = sum(g.true_values[i] < q.true_values[i] for _, g, q in plant_rows
                      for i in range(len(FIGURES)))
    cells = len(plant_rows) * len(FIGURES)
    out += ['', f'On the true angle: GPC within {VARIED_FACTOR:g}× of the targets on {true_met} '
            f'of {cells} figures, better than the PID on {true_better} of {cells}.']
    if not args.quick:
        out += ['', '## The paper\'s MVC on the nominal plant, seed 0', '',
                'Seeded with the model named (estimator adaptive; the zero check is repeated on '
                'every new estimate). "rails": share of samples at 0 or 10 V; "fallback": share '
                'of samples on the GPC fallback.', '']
        out += mvc_rows(nominal_model, arx22_model())
        progress('mvc rows done')
    header = [
        '# Robustness: adaptive GPC vs PID on the simulated PAM joint (issue 4)', '',
        f'`bench/bench_robustness.py{" --quick" if args.quick else ""}'
        f'{" --nominal-model" if args.nominal_model else ""} --seeds {n}` at commit '
        f'{_commit()}, {datetime.datetime.now().isoformat(timespec="minutes")}, '
        f'{time.perf_counter() - started:.0f} s. ROS-free core loop '
        '(`pam_control/core_loop.py`), figures by `pam_control/metrics.py`. Both laws at '
        'their defaults:', '',
        f'- GPC: {_defaults(GpcConfig())}', f'- PID: {_defaults(PidConfig())}', '',
        'Each seed and plant: its own 40 s PRBS run (5 ± 0.2 V, 60 ms bits) and '
        'least-squares integrator model '
        'seeding the estimator' + (' (varied plants: the nominal plant\'s model)'
                                   if args.nominal_model else '') + '. Worst step of the '
        'ladder 0→10→20→30°; sine 20° at 0.5 Hz over 20 s; 1.2 N·m load step at 5 s while '
        'holding 10°, back within 0.5°.', '']
    print('\n'.join(header + out))
    return 0


if __name__ == '__main__':
    sys.exit(main())
