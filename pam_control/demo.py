"""
``pam_demo``: the whole story on the simulated joint, from a PRBS bag to a Markdown report.

Usage::

    pam_demo --output DIR [--quick] [--scenarios a,b,...] [--laws gpc,pid,mvc,mvc_literal]
             [--no-bag]

1. A PRBS run (open loop, 5 ± 0.2 V, 60 ms bits, 40 s) recorded to a rosbag2, and a second one with
   another seed for validation.
2. Offline identification with LS, the simple GA and the MGA (``pam_identify``, in process): the
   paper's ARX(2,2) (report and model file), and the integrator-constrained 3rd-order model
   that the self-tuning GPC needs (DESIGN.md), least squares with its covariance; and the
   structure selection (``pam_identify structure``) of the integrator form beside it.
3. The integrator model loaded into ``mrls_estimator`` and ``mvc_controller``.
4. The paper's scenarios with each law through the whole loop (``pam_experiment``'s runner),
   plus the payload change on a fixed model to show what adaptation buys. ``mvc_literal`` (the
   paper's MVC with no refusal to cancel ``B``) runs on the ladder, the sine and the load step
   only, for :data:`LITERAL_DURATION`, seeded once with the paper's ARX(2,2)
   (``mvc_literal_arx22``) and once with the integrator model (``mvc_literal``).
5. ``DIR/report.md``: tables (identification, closed loop, issue 4's targets) and the figures.

Angles in reports are in degrees (the paper's unit). Errors print one line and exit with 2.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence, TextIO

import numpy as np

from pam_control.experiment import (EXPERIMENT_LAWS, ExperimentError, RunResult,
                                    comparison_table, run_scenario, write_results)
from pam_control.metrics import TrackingMetrics
from pam_control.mvc import MvcConfig, cancellation_problem
from pam_control.scenario import ScenarioError, find_scenario
from pam_identify.arx import ArxModel, ModelError
from pam_identify.model_file import load_model
from pam_sim.cli_parser import OneLineParser

__all__ = ['PAPER_SCENARIOS', 'QUICK_SCENARIOS', 'demo', 'main']

PROG = 'pam_demo'
PAPER_SCENARIOS = ('ladder', 'sine', 'sine_disturbance_11s', 'sine_disturbances_5s_11s',
                   'sine_high_load_disturbance_11s', 'ladder_lambda_097', 'ladder_lambda_099',
                   'hold_load_step', 'payload_change')
QUICK_SCENARIOS = ('hold_load_step', 'sine')
QUICK_DURATION = 6.0    # s, sine in --quick mode
FIXED = 'gpc_fixed'     # label of the GPC run on the fixed identified model
LITERAL = 'mvc_literal'                 # the paper's MVC taken literally (mvc.mvc_strict)
LITERAL_ARX22 = 'mvc_literal_arx22'     # the same, seeded with the paper's ARX(2,2)
LITERAL_SCENARIOS = ('ladder', 'sine', 'hold_load_step')
LITERAL_DURATION = 8.0  # s: it rails the valve from the start; the first ladder step is at 5 s
DEFAULT_LAWS = ('gpc', 'pid', 'mvc', LITERAL)


class DemoError(RuntimeError):
    """A step of the demo failed (the message says which)."""


def build_parser() -> argparse.ArgumentParser:
    """Build the command-line interface of ``pam_demo``."""
    parser = OneLineParser(prog=PROG, description='Record a PRBS experiment, identify the '
                           'joint (LS, GA, MGA), run the paper\'s scenarios with each control '
                           'law and write a Markdown report.')
    parser.add_argument('--output', type=Path, required=True, metavar='DIR',
                        help='folder for the bags, models, metrics, figures and report.md '
                        '(created if missing; the files of an earlier run in it are replaced)')
    parser.add_argument('--quick', action='store_true',
                        help='a short version (two scenarios, two laws, short PRBS runs)')
    parser.add_argument('--scenarios', help='comma-separated scenario names '
                        f'(default: {",".join(PAPER_SCENARIOS)})')
    parser.add_argument('--laws', help='comma-separated laws (default: '
                        f'{",".join(DEFAULT_LAWS)})')
    parser.add_argument('--no-bag', action='store_true',
                        help='do not record the closed-loop runs (the PRBS bags always are)')
    return parser


def _say(stream: TextIO, text: str) -> None:
    print(f'[{PROG}] {text}', file=stream, flush=True)


def _identify(arguments: list[str]) -> None:
    from pam_identify.cli import main as pam_identify

    code = pam_identify(arguments)
    if code != 0:
        raise DemoError(f'pam_identify {" ".join(arguments)} failed with exit code {code}')


def _model_line(model: ArxModel) -> str:
    form = 'A Δy = q^-d B u + c' if model.integrator else 'A y = q^-d B u + c'
    a = ', '.join(f'{v:.5g}' for v in model.a)
    b = ', '.join(f'{v:.4g}' for v in model.b)
    return f'{form}: a = [{a}], b = [{b}] rad/V, d = {model.delay}, c = {model.offset:.3g}'


def demo(output: Path, *, quick: bool = False, scenarios: Sequence[str] | None = None,
         laws: Sequence[str] | None = None, record_bags: bool = True,
         stream: TextIO | None = None) -> Path:
    """Run the whole story into ``output``; return the path of ``report.md``."""
    stream = stream or sys.stdout
    started = time.perf_counter()
    output.mkdir(parents=True, exist_ok=True)
    names = list(scenarios or (QUICK_SCENARIOS if quick else PAPER_SCENARIOS))
    laws = list(laws or (('gpc', 'pid') if quick else DEFAULT_LAWS))
    planned = [find_scenario(name) for name in names]

    # 1. excitation ------------------------------------------------------------------------
    prbs = find_scenario('prbs_identification')
    if quick:
        prbs = replace(prbs, duration=10.0)
    validation = replace(prbs, seed=prbs.seed + 1,
                         trajectory=replace(prbs.trajectory,
                                            prbs_seed=prbs.trajectory.prbs_seed + 1))
    _say(stream, f'1/5 PRBS runs: {prbs.description} ({prbs.duration:g} s), and one more with '
                 'another seed for validation')
    runs = {}
    for label, scenario in (('identification', prbs), ('validation', validation)):
        result = run_scenario(scenario, output_dir=output / 'prbs' / label)
        runs[label] = result
        _say(stream, f'    {label}: {result.metrics.samples} samples, angle '
                     f'{math.degrees(result.series.angle.min()):.1f}..'
                     f'{math.degrees(result.series.angle.max()):.1f} deg, bag {result.bag}')

    # 2. identification --------------------------------------------------------------------
    bag, validation_bag = runs['identification'].bag, runs['validation'].bag
    _say(stream, '2/5 identification (pam_identify): LS, simple GA and MGA on the paper\'s '
                 'ARX(2,2); least squares on the integrator-constrained 3rd-order model')
    ga_options = ['--generations', '20'] if quick else []
    _identify([str(bag), '--method', 'all', '--validate', str(validation_bag), '--quiet',
               '--out', str(output / 'model_arx22.yaml'),
               '--report-dir', str(output / 'identification')] + ga_options)
    _identify([str(bag), '--method', 'ls', '--integrator', '--na', '3', '--nb', '3',
               '--validate', str(validation_bag), '--quiet',
               '--out', str(output / 'model_gpc.yaml'),
               '--report-dir', str(output / 'identification_integrator')])
    _identify(['structure', str(bag), '--integrator', '--validate', str(validation_bag),
               '--top', '5', '--report-dir', str(output / 'structure')])

    # 3. models ----------------------------------------------------------------------------
    model = load_model(output / 'model_gpc.yaml')
    paper_model = load_model(output / 'model_arx22.yaml')
    _say(stream, f'3/5 model for estimator and controller: {_model_line(model)}')
    _say(stream, f'    the paper\'s ARX(2,2) beside it: {_model_line(paper_model)}')

    # 4. closed loop -----------------------------------------------------------------------
    plans = [(scenario, _jobs(scenario, laws, model, paper_model)) for scenario in planned]
    total = sum(len(jobs) for _, jobs in plans)
    _say(stream, f'4/5 closed loop: {len(planned)} scenario(s) x {", ".join(laws)} '
                 f'= {total} run(s)')
    results: list[RunResult] = []
    experiments = output / 'experiments'
    count = 0
    for scenario, jobs in plans:
        if quick and scenario.duration > QUICK_DURATION and scenario.name == 'sine':
            scenario = replace(scenario, duration=QUICK_DURATION)
        for label, law, job_model, overrides in jobs:
            count += 1
            run = scenario
            if law == LITERAL:
                run = replace(scenario, duration=min(scenario.duration, LITERAL_DURATION))
            result = run_scenario(run, law, model=job_model,
                                  output_dir=experiments / scenario.name / label,
                                  record_bag=record_bags, controller_overrides=overrides)
            result.law = label
            results.append(result)
            m = result.metrics
            _say(stream, f'    [{count}/{total}] {scenario.name} {label}: RMS '
                         f'{math.degrees(m.rms_error):.2f} deg, max '
                         f'{math.degrees(m.max_error):.2f} deg'
                         f'{", fallback used" if result.fallback_used else ""}'
                         f'{", DIVERGED" if m.diverged else ""} ({result.wall_seconds:.1f} s, '
                         f'{result.speed:.0f}x real time)')
    metrics_path = write_results(results, experiments)

    # 5. report ----------------------------------------------------------------------------
    report = output / 'report.md'
    report.write_text(_report(output, runs, model, paper_model, results, metrics_path,
                              time.perf_counter() - started))
    _say(stream, f'5/5 report: {report} ({time.perf_counter() - started:.0f} s in all)')
    return report


def _jobs(scenario: Any, laws: Sequence[str], model: ArxModel,
          paper_model: ArxModel) -> list[tuple[str, str, ArxModel, dict[str, Any]]]:
    """(label, law, initial model, controller overrides) of each run of ``scenario``."""
    jobs = []
    for law in laws:
        if law == LITERAL:
            if scenario.name in LITERAL_SCENARIOS:
                jobs += [(LITERAL_ARX22, law, paper_model, {}), (LITERAL, law, model, {})]
        else:
            jobs.append((law, law, model, {}))
    if scenario.name == 'payload_change':
        jobs.append((FIXED, 'gpc', model, {'adaptive': False}))
    return jobs


def _literal_mvc(results: Sequence[RunResult], model: ArxModel,
                 paper_model: ArxModel) -> list[str]:
    """Tell what the paper's MVC did: with its refusal (fallback) and taken literally."""
    runs = [r for r in results if r.law in ('mvc', LITERAL, LITERAL_ARX22)]
    if not runs:
        return []
    config = MvcConfig()
    checks = [(name, m, cancellation_problem(m, config)) for name, m in
              (('model_arx22.yaml', paper_model), ('model_gpc.yaml', model))]
    lines = ['### The paper\'s MVC', '',
             'The paper\'s law cancels B (eqs. 22, 27–29). The zero check on the identified '
             'models (`mvc` repeats it on every new estimate): '
             + '; '.join(f'`{name}`: {problem or "no zero of B on or outside the unit circle"}'
                         for name, _, problem in checks) + '.', '',
             f'`mvc` refuses to cancel such a zero and uses GPC instead; `{LITERAL}` '
             '(`mvc.mvc_strict: true`) applies the law literally, seeded with the integrator '
             f'model, `{LITERAL_ARX22}` seeded with the paper\'s ARX(2,2) (the estimator then '
             f'adapts that structure). Literal runs last at most {LITERAL_DURATION:g} s. '
             '"rails": share of samples with the valve at 0 or 10 V; "diverged": |error| > '
             '0.5 rad or a non-finite sample (metrics.py).', '',
             '| scenario | law | seeded with | duration [s] | rails | fallback (share of '
             'samples) | max error [deg] | RMS [deg] | diverged |',
             '|---|---|---|---|---|---|---|---|---|']
    for r in runs:
        m = r.metrics
        seeded = 'ARX(2,2)' if r.law == LITERAL_ARX22 else 'integrator 3rd order'
        diverged = f'YES, at {m.divergence_time:.2f} s' if m.diverged else 'no'
        lines.append(f'| {r.scenario.name} | {r.law} | {seeded} | {m.duration:.1f} | '
                     f'{m.saturation_fraction:.0%} | {r.fallback_fraction:.0%} | '
                     f'{math.degrees(m.max_error):.2f} | {math.degrees(m.rms_error):.2f} | '
                     f'{diverged} |')
    summary = []
    for label in (LITERAL_ARX22, LITERAL):
        group = [r for r in runs if r.law == label]
        if group:
            rails = [r.metrics.saturation_fraction for r in group]
            summary.append(f'`{label}` diverged in {sum(r.metrics.diverged for r in group)} of '
                           f'{len(group)} runs, valve on a rail {min(rails):.0%}–{max(rails):.0%} '
                           'of the samples')
    fallback = [r.fallback_fraction for r in runs if r.law == 'mvc']
    if fallback:
        summary.append(f'the refusing `mvc` ran on its GPC fallback for {min(fallback):.0%}–'
                       f'{max(fallback):.0%} of the samples of its {len(fallback)} run(s)')
    lines += ['', 'Taken literally: ' + '; '.join(summary) + '.']
    return lines + ['']


def _relative(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix()


def _identification_table(root: Path) -> list[str]:
    path = root / 'identification' / 'identification.json'
    document = json.loads(path.read_text())
    lines = ['| method | a | b [rad/V] | delay | criterion | MSE [rad²] | fitness 1/MSE | '
             'evaluations | generations | time [s] |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for method, entry in document.get('methods', {}).items():
        a = ', '.join(f'{v:.5g}' for v in entry.get('a', []))
        b = ', '.join(f'{v:.4g}' for v in entry.get('b', []))
        lines.append(f'| {method} | {a} | {b} | {entry.get("delay")} | '
                     f'{entry.get("criterion")} | {entry.get("mse", float("nan")):.4g} | '
                     f'{entry.get("fitness", float("nan")):.4g} | {entry.get("evaluations")} | '
                     f'{entry.get("generations")} | {entry.get("seconds", 0.0):.2f} |')
    return lines


def _structure_paragraph(root: Path, model: ArxModel) -> list[str]:
    """Say what ``pam_identify structure`` chose and where the model used stands beside it."""
    path = root / 'structure' / 'structure.json'
    document = json.loads(path.read_text())
    chosen = document['chosen']
    used = next((entry for entry in document['structures']
                 if (entry['na'], entry['nb'], entry['delay']) == (model.na, model.nb,
                                                                   model.delay)), None)

    def loss(entry: dict) -> str:
        value = entry.get('validation_loss')
        return '—' if value is None else f'{value:.4g} rad²'

    text = (f'Structure selection (`pam_identify structure --integrator --validate`, least '
            f'squares on {len(document["structures"])} structures, one-step prediction loss '
            f'on the validation bag): na = {chosen["na"]}, nb = {chosen["nb"]}, '
            f'd = {chosen["delay"]}, loss {loss(chosen)}')
    if used is not None:
        text += (f'; the model used here (na = {model.na}, nb = {model.nb}, d = {model.delay}) '
                 f'{loss(used)}, kept for control: GPC needs the response up to ≈ 1 Hz '
                 'right, not the whitest residual')
    return [text + f' ([structure.json]({_relative(path, root)})).', '',
            *_figures(root, root / 'structure')]


def _figures(root: Path, folder: Path) -> list[str]:
    return [f'![{p.stem}]({_relative(p, root)})' for p in sorted(folder.glob('*.png'))]


def _ladder_figures(metrics: TrackingMetrics | None
                    ) -> tuple[float | None, float | None, float | None]:
    """Worst overshoot [%], 2 % settling [s] (None: never settled), s.s. [°]; Nones: no run."""
    worst = None if metrics is None else metrics.worst_step()
    if worst is None:
        return None, None, None
    return worst.overshoot_percent, worst.settling_time, math.degrees(worst.steady_state_error)


def _rms_after(result: RunResult, time_s: float) -> float:
    """RMS tracking error [°] from ``time_s`` on."""
    series = result.series
    after = series.time >= time_s
    error = series.angle[after] - series.reference[after]
    return math.degrees(float(np.sqrt(np.mean(error ** 2))))


def _targets(results: Sequence[RunResult]) -> list[str]:
    """Issue 4's targets for the default law (gpc) beside the PID baseline of the same run."""
    by = {(r.scenario.name, r.law): r for r in results}
    rows = ['| target (issue 4) | gpc (default law) | pid (baseline) | gpc meets it | '
            'gpc better than pid |', '|---|---|---|---|---|']

    def text(value: float | None, unit: str, digits: int = 2) -> str:
        return 'never' if value is None else f'{value:.{digits}f}{unit}'

    def row(target: str, limit: float, gpc: float | None, pid: float | None, unit: str,
            digits: int = 2) -> None:
        meets = gpc is not None and gpc <= limit
        better = '—' if pid is None and gpc is None else (
            'yes' if gpc is not None and (pid is None or gpc < pid) else 'no')
        rows.append(f'| {target} | {text(gpc, unit, digits)} | {text(pid, unit, digits)} | '
                    f'{"yes" if meets else "no"} | {better} |')

    ladder, ladder_pid = by.get(('ladder', 'gpc')), by.get(('ladder', 'pid'))
    if ladder is not None and ladder.metrics.steps:
        gpc = _ladder_figures(ladder.metrics)
        pid = _ladder_figures(ladder_pid.metrics if ladder_pid is not None else None)
        row('ladder: overshoot ≤ 2 %', 2.0, gpc[0], pid[0], ' %', 1)
        row('ladder: 2 % settling ≤ 0.8 s after each step', 0.8, gpc[1], pid[1], ' s')
        row('ladder: steady-state error ≤ 0.05°', 0.05, gpc[2], pid[2], '°', 3)
        # the encoder's 0.1° count is 1 % of a 10° step: the same two figures without it
        if ladder.true_metrics is not None and ladder_pid is not None \
                and ladder_pid.true_metrics is not None:
            gpc, pid = (_ladder_figures(r.true_metrics) for r in (ladder, ladder_pid))
            row('ladder, true angle: overshoot ≤ 2 %', 2.0, gpc[0], pid[0], ' %', 1)
            row('ladder, true angle: steady-state error ≤ 0.05°', 0.05, gpc[2], pid[2], '°', 3)
    sine, sine_pid = by.get(('sine', 'gpc')), by.get(('sine', 'pid'))
    if sine is not None:
        row('sine 20° at 0.5 Hz: RMS error ≤ 1°', 1.0, math.degrees(sine.metrics.rms_error),
            math.degrees(sine_pid.metrics.rms_error) if sine_pid else None, '°')
    hold, hold_pid = by.get(('hold_load_step', 'gpc')), by.get(('hold_load_step', 'pid'))
    if hold is not None and hold.metrics.disturbances:
        pid_recovery = (hold_pid.metrics.disturbances[0].recovery_time
                        if hold_pid is not None and hold_pid.metrics.disturbances else None)
        row('1.2 N·m load step: back within 0.5° in ≤ 0.6 s', 0.6,
            hold.metrics.disturbances[0].recovery_time, pid_recovery, ' s')
    adaptive, fixed = by.get(('payload_change', 'gpc')), by.get(('payload_change', FIXED))
    if adaptive is not None and fixed is not None:
        change = min((t for t, _ in adaptive.scenario.disturbance_events()), default=0.0)
        ratio = _rms_after(fixed, change) / max(_rms_after(adaptive, change), 1e-9)
        stable = not adaptive.metrics.diverged
        fixed_state = 'diverged' if fixed.metrics.diverged else 'below the divergence threshold'
        rows.append(
            f'| inertia ×2 at {change:g} s: the adaptive law stays stable where the same law on '
            f'the fixed model does not | adaptive: RMS {_rms_after(adaptive, change):.2f}° after '
            f'the change, {"diverged" if adaptive.metrics.diverged else "bounded"} | fixed model: '
            f'RMS {_rms_after(fixed, change):.2f}° after the change '
            f'({ratio:.1f}×), {fixed_state}'
            f' | {"yes" if stable and ratio >= 3 else "no"} (fixed ≥ 3× adaptive) | — |')
    return rows


def _report(root: Path, runs: dict[str, RunResult], model: ArxModel, paper_model: ArxModel,
            results: Sequence[RunResult], metrics_path: Path, seconds: float) -> str:
    prbs = runs['identification']
    lines = [
        '# pam_manipulator demo report', '',
        f'Generated by `pam_demo` on {datetime.datetime.now().isoformat(timespec="seconds")} '
        f'in {seconds:.0f} s, on the simulated PAM joint (`joint_sim`, lockstep). Angles in '
        'degrees (the paper\'s unit); files and topics are SI.', '',
        '## 1. Excitation', '',
        f'{prbs.scenario.description}: {prbs.metrics.samples} samples, Ts = 10 ms, recorded to '
        f'`{_relative(prbs.bag, root)}` (validation run: '
        f'`{_relative(runs["validation"].bag, root)}`).', '',
        '## 2. Identification (paper §2–3, Table 1)', '',
        'The paper\'s ARX(2,2) by least squares, the simple GA and the MGA '
        '(`pam_identify --method all`):', '']
    lines += _identification_table(root)
    lines += ['', f'Model file written: `model_arx22.yaml` ({_model_line(paper_model)}).', '',
              'For control, DESIGN.md found that the integrator-constrained 3rd-order model '
              'matches the plant\'s frequency response where ARX(2,2) does not: least squares '
              f'with its covariance, `model_gpc.yaml` ({_model_line(model)}); it seeds the '
              'estimator and the controller in every closed-loop run below.', '']
    for folder in ('identification', 'identification_integrator'):
        tables = sorted((root / folder).glob('*.md'))
        if tables:
            lines.append(f'Full report of `{folder}` (Table 1 in rad and deg, validation fit): '
                         + ', '.join(f'[{t.name}]({_relative(t, root)})' for t in tables) + '.')
    lines.append('')
    lines += _figures(root, root / 'identification')
    lines += ['', *_structure_paragraph(root, model)]
    lines += ['', '## 3. Closed loop (paper §7, Figures 10–15)', '',
              'Every run: `joint_sim` (lockstep), `mrls_estimator`, `mvc_controller`, '
              '`trajectory_generator` and `bag_recorder` as nodes of one process on one '
              f'executor. All figures: `{_relative(metrics_path, root)}`.', '',
              comparison_table(results), '',
              'Overshoot and settling: the worst step; s.s. error: the worst step (or the last '
              '0.5 s); recovery: the worst disturbance onset, back within 0.5° (or the error '
              'level before it); s.s. true: the same on `ground_truth/joint_states`, the '
              'simulated joint\'s angle without the encoder\'s 0.1° count and 0.02° noise. '
              '`mvc` is the paper\'s law: where B has a zero on or outside '
              'the unit circle it refuses to cancel it and falls back to GPC ("fallback": the '
              'share of samples on it).', '']
    lines += _literal_mvc(results, model, paper_model)
    lines += ['## 4. Targets', '']
    lines += _targets(results)
    lines += ['', '## 5. Figures', '']
    for name in dict.fromkeys(r.scenario.name for r in results):
        folder = metrics_path.parent / name
        lines += [f'### {name}', '']
        if (folder / 'compare.png').exists():
            lines.append(f'![{name} compared]({_relative(folder / "compare.png", root)})')
        if (folder / 'holding.png').exists():
            lines.append(f'![{name} holding: reading and true angle]'
                         f'({_relative(folder / "holding.png", root)})')
        for result in results:
            if result.scenario.name == name:
                png = folder / result.law / 'run.png'
                lines.append(f'![{name} {result.law}]({_relative(png, root)})')
        lines.append('')
    return '\n'.join(lines) + '\n'


def _split(text: str | None, allowed: Sequence[str] | None, what: str) -> list[str] | None:
    if text is None:
        return None
    items = [item.strip() for item in text.split(',') if item.strip()]
    bad = [item for item in items if allowed is not None and item not in allowed]
    if not items or bad:
        raise DemoError(f'--{what} takes {",".join(allowed or [])}, got {text!r}')
    return items


def main(args: list[str] | None = None) -> int:
    """Console-script entry point; returns the exit code."""
    options = build_parser().parse_args(sys.argv[1:] if args is None else args)
    try:
        report = demo(options.output, quick=options.quick,
                      scenarios=_split(options.scenarios, None, 'scenarios'),
                      laws=_split(options.laws, EXPERIMENT_LAWS, 'laws'),
                      record_bags=not options.no_bag)
    except (DemoError, ExperimentError, ScenarioError, ModelError, OSError) as err:
        print(f'{PROG}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130
    print(f'report: {report}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
