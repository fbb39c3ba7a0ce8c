"""
``pam_identify``: identify the joint's ARX model offline from a rosbag2 bag (LS, GA, MGA).

Usage::

    pam_identify BAG [--method ls|ga|mga|all] [--criterion simulation|prediction] [--na 2]
                 [--nb 2] [--integrator] [--delay auto|N] [--seed S]
                 [--input-topic valve_command] [--output-topic joint_states] [--joint pam_joint]
                 [--validate BAG2] [--out MODEL.yaml] [--report-dir DIR]
    pam_identify reindex BAG [BAG ...]     # rebuild metadata.yaml of a bag whose recorder died,
                                           # once it has exited (files are repaired in place)
    pam_identify structure BAG [--validate BAG2] [--integrator]   # choose na, nb, d first

Examples::

    pam_identify prbs_bag --out params/model.yaml             # MGA, ARX(2,2), delay searched
    pam_identify prbs_bag --method all --report-dir report --validate prbs_bag_2
    pam_identify prbs_bag --method ls --integrator --na 3 --nb 3 --out params/model_gpc.yaml

The model (paper eqs. 5, 8) is ``A(q^-1) y(k) = q^-d B(q^-1) u(k) + c`` with
``A = 1 + a1 q^-1 + ... + a_na q^-na`` and ``B = b1 q^-1 + ... + b_nb q^-nb``; ``y`` is the
joint angle [rad] (``JointState.position`` of ``--joint`` at ``header.stamp``), ``u`` the valve
voltage [V] minus 5 V (``Float64`` on ``--input-topic`` at its log time), held over
``[t_k, t_(k+1))`` (zero-order hold: ``u(k)`` is the last command logged before ``t_(k+1)``).
``--integrator`` fits ``A Δy = q^-d B u + c`` instead.

Outputs are written only once everything has succeeded (to a temporary file, then renamed); bad
input (missing or damaged bag, missing topic, wrong type, too few samples, NaN, timestamps
going backwards, unusable options) prints one line ``pam_identify: error: ...`` on stderr and
exits with code 2, writing nothing.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence, TextIO

from pam_identify.arx import ModelError
from pam_identify.bag_io import BagError, IdentificationData, one_line, read_identification_data
from pam_identify.bag_repair import reindex_bag
from pam_identify.ga import GaSettings
from pam_identify.identification import MAX_ORDER, identify
from pam_identify.model_file import save_model
from pam_identify.objective import MAX_DELAY, IdentificationError
from pam_sim.cli_parser import EXIT_BAD_INPUT, OneLineParser
from pam_sim.parameters import ConfigError

__all__ = ['identify_bag', 'read_bags', 'build_parser', 'add_data_arguments', 'main',
           'METHODS']

PROG = 'pam_identify'
METHODS = ('ls', 'ga', 'mga')
EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_CODES_HELP = ('exit codes: 0 success, 2 bad input (one line on stderr, nothing written),\n'
                   '  1 an output could not be written.')


class OutputError(ValueError):
    """An output location cannot be written; carries the path."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f'{path}: {reason}')
        self.path = path


def _check_output_location(path: Path, *, directory: bool) -> None:
    """Refuse before any work a target whose parent is missing or that has the wrong kind."""
    parent = path.resolve().parent
    if not parent.is_dir():
        raise OutputError(path, f'directory {parent} does not exist')
    if not os.access(parent, os.W_OK):
        raise OutputError(path, f'directory {parent} is not writable')
    if path.exists() and path.is_dir() != directory:
        raise OutputError(path, 'exists and is a ' + ('file' if directory else 'directory'))


def _min_samples(na: int, nb: int, integrator: bool) -> int:
    """Fewest samples worth identifying from: ten per parameter, beyond the delay window."""
    return max(20, 10 * (na + nb + 1) + MAX_DELAY + nb + int(integrator))


def _choose(results: dict[str, Any]) -> str:
    """Pick the method whose model ``--out`` writes: the highest fitness, MGA on ties."""
    def key(method: str) -> tuple[float, bool]:
        fitness = float(results[method].fitness)
        return (-fitness if not math.isnan(fitness) else math.inf, method != 'mga')
    return min(results, key=key)


def _settings(generations: int | None, population: int | None,
              encoding: str | None) -> GaSettings | None:
    """
    GA settings with the given overrides (``None`` everywhere keeps the paper's defaults).

    A population smaller than the paper's D = 25 parents shrinks D and ρ with it.
    """
    if generations is None and population is None and encoding is None:
        return None
    default = GaSettings()
    overrides: dict[str, Any] = {}
    if generations is not None:
        overrides['max_generations'] = generations
    if population is not None:
        overrides['population_size'] = population
        overrides['parents'] = min(default.parents, population)
        overrides['survivors'] = min(default.survivors, overrides['parents'], population - 1)
    if encoding is not None:
        overrides['encoding'] = encoding
    return replace(default, **overrides)


def read_bags(bag: Path, validate: Path | None, **read: Any
              ) -> tuple[IdentificationData, IdentificationData | None]:
    """
    Read the estimation bag and, when given, the validation bag alike.

    ``read``: the keyword arguments of ``read_identification_data``. Raises ``BagError`` when
    the two sample times differ by more than 1 %.
    """
    data = read_identification_data(bag, **read)
    validation = read_identification_data(validate, **read) if validate else None
    if validation is not None and not math.isclose(
            validation.sample_time, data.sample_time, rel_tol=0.01):
        raise BagError(validate, f'sample time {validation.sample_time * 1e3:.4g} ms differs '
                                 f'from the {data.sample_time * 1e3:.4g} ms of {bag}')
    return data, validation


def identify_bag(bag: Path, *, method: str = 'mga', criterion: str = 'simulation', na: int = 2,
                 nb: int = 2, integrator: bool = False, offset: bool | None = None,
                 delay: int | None = None, seed: int = 0,
                 input_topic: str = 'valve_command', output_topic: str = 'joint_states',
                 joint: str = 'pam_joint', input_offset: float = 5.0, max_jitter: float = 0.5,
                 validate: Path | None = None, out: Path | None = None,
                 report_dir: Path | None = None, generations: int | None = None,
                 population: int | None = None, encoding: str | None = None,
                 refine: bool = True, quiet: bool = False,
                 stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """
    Identify the ARX model in ``bag`` and write the model file and the report.

    Returns
    -------
    int
        0 on success, 2 on bad input (one line on ``stderr``, nothing written), 1 when an
        output could not be written.

    """
    stdout = stdout or sys.stdout
    stderr = stderr or sys.stderr
    methods = METHODS if method == 'all' else (method,)
    try:
        for target, is_dir in ((out, False), (report_dir, True)):
            if target is not None:
                _check_output_location(target, directory=is_dir)
        read = {'input_topic': input_topic, 'output_topic': output_topic, 'joint': joint,
                'input_offset': input_offset, 'max_jitter': max_jitter,
                'min_samples': _min_samples(na, nb, integrator)}
        data, validation = read_bags(bag, validate, **read)
        settings = _settings(generations, population, encoding)
        results = {}
        for name in methods:
            results[name] = identify(
                name, data.u, data.y, na=na, nb=nb, integrator=integrator, delay=delay,
                criterion=criterion, seed=seed, sample_time=data.sample_time,
                settings=settings, refine=refine, offset=offset,
                progress=None if quiet else _progress_printer(name, stderr))
    except (BagError, ConfigError, IdentificationError, ModelError, OutputError) as err:
        print(f'{PROG}: error: {one_line(str(err))}', file=stderr)
        return EXIT_BAD_INPUT
    chosen = _choose(results)
    try:
        _write_outputs(out, report_dir, results, data, validation, chosen)
    except OSError as err:
        print(f'{PROG}: error: could not write outputs: {one_line(str(err))}', file=stderr)
        return EXIT_FAILURE
    _print_summary(stdout, results, data, validation, chosen if out else None, out, report_dir)
    return EXIT_OK


def _progress_printer(method: str, stream: TextIO) -> Any:
    def progress(generation: int, best_fitness: float) -> None:
        mse = 1.0 / best_fitness if best_fitness > 0 else math.inf
        print(f'{PROG}: {method} generation {generation}: best fitness {best_fitness:.6g} '
              f'1/rad² (MSE {mse:.4g} rad²)', file=stream, flush=True)
    return progress


def _write_outputs(out: Path | None, report_dir: Path | None, results: dict[str, Any],
                   data: IdentificationData, validation: IdentificationData | None,
                   chosen: str) -> None:
    """
    Render the report into a folder beside its target, write the model, then move the report in.

    The model file is written by ``save_model`` (atomic, its mode kept or 0644) once the report
    has rendered: a rendering failure writes nothing, a failed model write leaves the former
    model and report as they were.
    """
    from pam_identify.report import ALL_REPORT_FILES, write_report

    staging: Path | None = None
    try:
        if report_dir is not None:
            staging = Path(tempfile.mkdtemp(prefix=f'.{report_dir.name}.',
                                            dir=report_dir.resolve().parent))
            write_report(staging, results, data, validation, chosen if out else None)
        if out is not None:
            result = results[chosen]
            stamp = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
            save_model(out, result.model, comment=(
                f'ARX model identified by {PROG} ({chosen}, criterion {result.criterion}, '
                f'MSE {result.mse:.6g} rad²) from {data.path}\n'
                f'{data.samples} samples, Ts = {data.sample_time:g} s, {stamp}\n'
                'load with: --ros-args --params-file <this file>'))
        if staging is not None and report_dir is not None:
            report_dir.mkdir(exist_ok=True)
            fresh = {item.name for item in staging.iterdir()}
            for item in staging.iterdir():
                os.replace(item, report_dir / item.name)
            for name in set(ALL_REPORT_FILES) - fresh:  # e.g. validation.png of a former run
                (report_dir / name).unlink(missing_ok=True)
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)


def _print_summary(stream: TextIO, results: dict[str, Any], data: IdentificationData,
                   validation: IdentificationData | None, chosen: str | None, out: Path | None,
                   report_dir: Path | None) -> None:
    from pam_identify.report import fit_percent, simulate_model

    print(f'{data.path}: {data.samples} samples, Ts = {data.sample_time * 1e3:.4g} ms, '
          f'y = {data.output_topic} {data.joint} [rad] at {data.output_time_source}, '
          f'u = {data.input_topic} - {data.input_offset:g} V', file=stream)
    if data.held_periods:
        print(f'note: {data.held_periods} of {data.samples - 1} sample periods have no '
              f'{data.input_topic} message of their own, u held from the one before (messages '
              'lost, e.g. by a recorder that fell behind, or an input slower than the samples)',
              file=stream)
    drifting = []
    for name, result in results.items():
        model = result.model
        fit = fit_percent(data.y, simulate_model(model, data))
        if model.integrator and fit < 0.0:
            drifting.append(name)
        text = (f'{name:>3}: a = [{", ".join(f"{v:.6g}" for v in model.a)}], '
                f'b = [{", ".join(f"{v:.6g}" for v in model.b)}] rad/V, d = {model.delay}, '
                f'{result.criterion} MSE {result.mse:.4g} rad², fit {fit:.1f} %')
        if validation is not None:
            y_val = simulate_model(model, validation)
            text += f', validation fit {fit_percent(validation.y, y_val):.1f} %'
        print(text + f', {result.evaluations} evaluations, {result.seconds:.2f} s', file=stream)
    if drifting:
        print(f'note: {", ".join(drifting)}: an integrator model run free over the whole record '
              'adds up every error of its gain (the joint integrates the valve voltage), so a '
              'negative fit is expected; its one-step error, the criterion of least squares, '
              'and the closed loop judge it (GPC predicts 0.25 s ahead from each measurement)',
              file=stream)
    if out is not None:
        print(f'model ({chosen}) written to {out}', file=stream)
    if report_dir is not None:
        print(f'report written to {report_dir}', file=stream)


def _delay(text: str) -> int | None:
    if text == 'auto':
        return None
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer, got {text!r}") from None
    if not 0 <= value <= MAX_DELAY:
        raise argparse.ArgumentTypeError(f'delay must lie in 0..{MAX_DELAY} samples, got {value}')
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {value}')
    return value


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``pam_identify``."""
    parser = OneLineParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            'Identify the ARX model of the PAM joint offline from a rosbag2 bag (paper §2-3).\n\n'
            'Model (eqs. 5, 8): A(q^-1) y(k) = q^-d B(q^-1) u(k) + c,\n'
            '  A = 1 + a1 q^-1 + ... + a_na q^-na,  B = b1 q^-1 + ... + b_nb q^-nb,\n'
            '  y = joint angle [rad] (JointState.position at header.stamp),\n'
            '  u = valve voltage - 5 V [V] (Float64 at its log time), held over [t_k, t_k+1):\n'
            '      u(k) = the last command logged before t_k+1 (zero-order hold),\n'
            '  d = extra dead time [samples] beyond the one-sample lag of b1.\n'
            'With --integrator: A(q^-1) Δy(k) = q^-d B(q^-1) u(k) + c.\n'
            'Fitness F = 1/MSE [1/rad²] (eqs. 3, 6) of the chosen criterion.'),
        epilog=(
            'outputs:\n'
            '  --out: a ROS 2 parameter file (/**: ros__parameters: model: {a, b, delay,\n'
            '    integrator, offset, sample_time, input_offset, output_unit, covariance,\n'
            '    noise_variance}) for mrls_estimator and mvc_controller (--ros-args\n'
            '    --params-file FILE). With --method all it holds the method with the highest\n'
            '    fitness (MGA on ties); noise_variance (sigma^2 of the model\'s one-step\n'
            '    prediction error [rad^2]) and the covariance sigma^2 inv(Phi^T Phi) over the\n'
            '    data\'s regression with that sigma^2, for every method.\n'
            '  --report-dir: identification.json, identification.md (Table 1 in rad and in\n'
            '    degrees), data.png, convergence.png (Figs. 3-4), outputs.png (Fig. 5),\n'
            '    frequency_response.png (Fig. 6, beside a Welch estimate), residuals.png,\n'
            '    residual_tests.png (whiteness of the one-step prediction error over lags\n'
            '    1..25 and its cross-correlation with the input over -25..25, at 99 %, as\n'
            '    MATLAB resid) and\n'
            '    with --validate validation.png (fit % = 100 (1 - NRMSE), as MATLAB compare).\n'
            'Progress per generation goes to stderr; the summary to stdout.\n'
            + EXIT_CODES_HELP + '\n'
            'A bag whose recorder was killed (no metadata.yaml): pam_identify reindex BAG.\n'
            'Orders and delay not known: pam_identify structure BAG (--help: how it chooses).'))
    parser.add_argument('bag', type=Path, metavar='BAG',
                        help='rosbag2 directory (mcap or sqlite3) or a single .mcap/.db3 file')
    parser.add_argument('--method', choices=(*METHODS, 'all'), default='mga',
                        help='ls: least squares (equation error); ga: simple '
                             'binary GA (paper baseline); mga: the modified GA of §2.2 with a '
                             'final local refinement; all: the three (default: %(default)s)')
    parser.add_argument('--criterion', choices=('simulation', 'prediction'),
                        default='simulation',
                        help='GA/MGA objective: free-run output error (simulation) or one-step '
                             'prediction error; LS always minimises the equation error but is '
                             'reported with this criterion (default: %(default)s)')
    parser.add_argument('--na', type=_positive_int, default=2,
                        help=f'order of A(q^-1), 1..{MAX_ORDER} (default: %(default)s)')
    parser.add_argument('--nb', type=_positive_int, default=2,
                        help=f'number of B coefficients, 1..{MAX_ORDER} (default: %(default)s)')
    parser.add_argument('--integrator', action='store_true',
                        help='fit the integrator-constrained form A Δy = q^-d B u + c that the '
                             'GPC controller needs')
    parser.add_argument('--offset', action=argparse.BooleanOptionalAction, default=None,
                        help='estimate the constant c (default: only with --integrator)')
    parser.add_argument('--delay', type=_delay, default=None, metavar='auto|N',
                        help=f'extra dead time d [samples], 0..{MAX_DELAY}, or auto to search '
                             'it (default: auto)')
    parser.add_argument('--seed', type=int, default=0,
                        help='random seed of the GA/MGA (default: %(default)s)')
    parser.add_argument('--validate', type=Path, metavar='BAG2',
                        help='second bag: report the fit %% of every model on it')
    parser.add_argument('--out', type=Path, metavar='MODEL.yaml',
                        help='write the model as a ROS 2 parameter file')
    parser.add_argument('--report-dir', type=Path, metavar='DIR',
                        help='write identification.json, the table and the PNG figures here')
    parser.add_argument('--generations', type=_positive_int, metavar='N',
                        help='GA/MGA: hard cap on generations (default: 1000; the search stops '
                             'earlier after Lt = 50 generations without improvement)')
    parser.add_argument('--population', type=_positive_int, metavar='N',
                        help='GA/MGA: population size (default: the paper\'s N = 100)')
    parser.add_argument('--encoding', choices=('poles', 'literal'),
                        help="GA/MGA chromosome layout: 'poles' (default: genes for the poles, "
                             "the zero split and a solved gain, Gray-coded) or 'literal' (every "
                             "coefficient over [-2, 2] as in the paper, which cannot reach the "
                             'optimum; kept to show the difference)')
    parser.add_argument('--no-refine', dest='refine', action='store_false',
                        help='GA/MGA: skip the final local output-error refinement (when it '
                             'runs, the JSON reports it separately under "refinement")')
    parser.add_argument('--quiet', action='store_true',
                        help='no progress on stderr')
    add_data_arguments(parser)
    return parser


def add_data_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options that say where in the bag ``u`` and ``y`` are (every subcommand's)."""
    parser.add_argument('--input-topic', default='valve_command',
                        help='std_msgs/Float64 valve voltage topic [V] (default: %(default)s; '
                             'valve_applied is what the simulator actually held)')
    parser.add_argument('--output-topic', default='joint_states',
                        help='sensor_msgs/JointState topic (default: %(default)s)')
    parser.add_argument('--joint', default='pam_joint',
                        help='joint name in JointState.name (default: %(default)s)')
    parser.add_argument('--input-offset', type=float, default=5.0, metavar='V',
                        help='voltage removed from the input [V] (default: %(default)s, the '
                             "valve's closed centre)")
    parser.add_argument('--max-jitter', type=float, default=0.5, metavar='FRACTION',
                        help='largest deviation of a sample period from the median, as a '
                             'fraction of it (default: %(default)s)')


def build_reindex_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``pam_identify reindex``."""
    parser = OneLineParser(
        prog=f'{PROG} reindex', description=(
            'Rebuild metadata.yaml of a rosbag2 bag directory from its storage files, like '
            '`ros2 bag reindex`: for a bag whose recorder was killed (SIGKILL, power loss) '
            'before closing it, and only once that recorder has exited: the storage files are '
            'repaired in place (a torn mcap tail is cut, its chunks indexed and the footer '
            'written, an open '
            'sqlite3 transaction rolled back), so a file some process still holds open for '
            'writing is refused (checked through /proc on Linux). An existing metadata.yaml '
            'is replaced. Prints '
            'one line per bag (topics, counts, repairs); exit code 2 and one line on stderr '
            'when a bag cannot be rebuilt.'))
    parser.add_argument('bags', type=Path, nargs='+', metavar='BAG',
                        help='bag directory (holding .mcap or .db3 files)')
    return parser


def reindex_main(argv: Sequence[str]) -> int:
    """``pam_identify reindex BAG [BAG ...]``; returns the exit code."""
    args = build_reindex_parser().parse_args(argv)
    status = EXIT_OK
    for bag in args.bags:
        try:
            print(reindex_bag(bag).summary())
        except (BagError, OSError) as err:
            print(f'{PROG}: error: {one_line(str(err))}', file=sys.stderr)
            status = EXIT_BAD_INPUT
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point (``reindex`` as first argument: :func:`reindex_main`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ['reindex']:
        return reindex_main(argv[1:])
    if argv[:1] == ['structure']:
        from pam_identify.structure_cli import structure_main

        return structure_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return identify_bag(**vars(args))
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted, nothing written', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
