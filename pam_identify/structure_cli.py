"""
``pam_identify structure``: choose the ARX orders and delay from a bag (``arxstruc``/``selstruc``).

Usage::

    pam_identify structure BAG [--validate BAG2] [--max-na 4] [--max-nb 4] [--max-delay 7]
                           [--integrator] [--criterion mdl|aic|fpe|validation] [--top 10]
                           [--report-dir DIR]

Least squares on every structure of the grid (:mod:`pam_identify.structure`), a table of the
best ones by the criterion, and the ``pam_identify`` command that identifies the chosen one.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Callable, Sequence, TextIO

from pam_identify.bag_io import BagError, one_line
from pam_identify.cli import (EXIT_CODES_HELP, EXIT_FAILURE, EXIT_OK, PROG, add_data_arguments,
                              build_parser, read_bags)
from pam_identify.identification import MAX_ORDER
from pam_identify.objective import MAX_DELAY, IdentificationError
from pam_identify.structure import (CRITERIA, StructureFit, StructureGrid, best_structure,
                                    scan_structures)
from pam_sim.cli_parser import EXIT_BAD_INPUT, OneLineParser

__all__ = ['build_structure_parser', 'structure_main', 'STRUCTURE_REPORT_FILES']

STRUCTURE_REPORT_FILES = ('structure.json', 'structure.png')
#: The data options passed on to the printed ``pam_identify`` command when not at their default.
DATA_OPTIONS = ('input_topic', 'output_topic', 'joint', 'input_offset', 'max_jitter')


def _grid_int(low: int, high: int) -> Callable[[str], int]:
    """Return an argparse type that accepts an integer in ``low..high``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected an integer, got {text!r}') from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f'expected {low}..{high}, got {value}')
        return value
    return parse


def build_structure_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``pam_identify structure``."""
    parser = OneLineParser(
        prog=f'{PROG} structure', formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            'Choose the orders na, nb and the delay d of the ARX model from a bag, as MATLAB\'s\n'
            'arxstruc/selstruc: least squares (eq. 8) on every structure of the grid, all on\n'
            'the same regression rows, and per structure the loss V = RSS/M (mean square\n'
            'equation error, of Δy with --integrator), Akaike\'s FPE = V (1 + p/M)/(1 - p/M),\n'
            'AIC = ln V + 2p/M, Rissanen\'s MDL = V (1 + p ln M / M) (Ljung 1999, §16.4) and,\n'
            'with --validate, the mean square one-step prediction error on the second bag.\n'
            'The lowest value of --criterion wins (ties: fewer parameters).'),
        epilog=(
            'outputs: the --top structures by the criterion on stdout and the pam_identify\n'
            'command that identifies the chosen one; --report-dir: structure.json (every fit)\n'
            'and structure.png (the best loss per number of parameters).\n'
            + EXIT_CODES_HELP))
    parser.add_argument('bag', type=Path, metavar='BAG',
                        help='rosbag2 directory (mcap or sqlite3) or a single .mcap/.db3 file')
    parser.add_argument('--validate', type=Path, metavar='BAG2',
                        help='validation bag (default criterion then: validation)')
    parser.add_argument('--max-na', type=_grid_int(1, MAX_ORDER), default=4, metavar='N',
                        help=f'largest order of A, 1..{MAX_ORDER} (default: %(default)s)')
    parser.add_argument('--max-nb', type=_grid_int(1, MAX_ORDER), default=4, metavar='N',
                        help=f'largest number of B coefficients, 1..{MAX_ORDER} '
                             '(default: %(default)s)')
    parser.add_argument('--max-delay', type=_grid_int(0, MAX_DELAY), default=MAX_DELAY,
                        metavar='D', help=f'largest extra dead time d [samples], 0..{MAX_DELAY} '
                                          '(default: %(default)s)')
    parser.add_argument('--integrator', action='store_true',
                        help='the integrator-constrained form A Δy = q^-d B u + c (GPC\'s)')
    parser.add_argument('--offset', action=argparse.BooleanOptionalAction, default=None,
                        help='estimate the constant c (default: only with --integrator)')
    parser.add_argument('--criterion', choices=CRITERIA,
                        help='what chooses (default: validation with --validate, else mdl)')
    parser.add_argument('--top', type=_grid_int(1, 1000), default=10, metavar='N',
                        help='structures listed (default: %(default)s)')
    parser.add_argument('--report-dir', type=Path, metavar='DIR',
                        help='write structure.json and structure.png here')
    add_data_arguments(parser)
    return parser


def _fit_entry(fit: StructureFit) -> dict:
    """Return the JSON entry of one fit (a non-finite figure as ``null``)."""
    model = fit.model
    entry = {'na': model.na, 'nb': model.nb, 'delay': model.delay, 'parameters': fit.parameters,
             'a': list(model.a), 'b': list(model.b), 'c': model.offset}
    for name in ('loss', 'fpe', 'aic', 'mdl', 'validation_loss'):
        value = getattr(fit, name)
        if value is not None:   # AIC = ln V is -inf on noise-free data: null in JSON
            entry[name] = value if math.isfinite(value) else None
    return entry


def _command(args: argparse.Namespace, fit: StructureFit, grid: StructureGrid) -> str:
    """Return the ``pam_identify`` command (shell-quoted) that fits ``fit``'s structure."""
    model = fit.model
    words = [PROG, str(args.bag), '--method', 'ls', '--na', str(model.na),
             '--nb', str(model.nb), '--delay', str(model.delay)]
    if grid.integrator:
        words.append('--integrator')
    if args.offset is not None and args.offset != grid.integrator:
        words.append('--offset' if args.offset else '--no-offset')
    defaults = build_parser().parse_args([str(args.bag)])
    for name in DATA_OPTIONS:
        if getattr(args, name) != getattr(defaults, name):
            words += ['--' + name.replace('_', '-'), str(getattr(args, name))]
    if args.validate is not None:
        words += ['--validate', str(args.validate)]
    return shlex.join(words)


def _print_table(stream: TextIO, fits: list[StructureFit], criterion: str, top: int) -> None:
    """Print the ``top`` fits by ``criterion``, best first."""
    ranked = sorted(fits, key=lambda f: (f.criterion(criterion), f.parameters))[:top]
    validated = fits[0].validation_loss is not None
    header = (f'{"na":>3} {"nb":>3} {"d":>2} {"p":>3} {"loss V":>11} {"FPE":>11} {"AIC":>9} '
              f'{"MDL":>11}' + (f' {"validation":>11}' if validated else ''))
    print(header, file=stream)
    for fit in ranked:
        line = (f'{fit.model.na:3d} {fit.model.nb:3d} {fit.model.delay:2d} {fit.parameters:3d} '
                f'{fit.loss:11.4e} {fit.fpe:11.4e} {fit.aic:9.3f} {fit.mdl:11.4e}')
        if validated:
            line += f' {fit.validation_loss:11.4e}'
        print(line, file=stream)


def _plot(path: Path, fits: list[StructureFit], criterion: str, chosen: StructureFit) -> None:
    """Plot the best loss per number of parameters (``selstruc``'s figure), the chosen marked."""
    from matplotlib.figure import Figure

    loss_of = (lambda f: f.validation_loss) if criterion == 'validation' else (lambda f: f.loss)
    counts = sorted({f.parameters for f in fits})
    best = [min((f for f in fits if f.parameters == p), key=loss_of) for p in counts]
    figure = Figure(figsize=(9, 4.5), layout='constrained')
    axis = figure.subplots()
    axis.bar(counts, [loss_of(f) for f in best], color='tab:blue', alpha=0.7,
             label='lowest loss with p parameters')
    axis.bar([chosen.parameters], [loss_of(chosen)], color='tab:red',
             label=f'chosen by {criterion}: na={chosen.model.na}, nb={chosen.model.nb}, '
                   f'd={chosen.model.delay}')
    for p, fit in zip(counts, best):
        axis.annotate(f'{fit.model.na},{fit.model.nb},{fit.model.delay}', (p, loss_of(fit)),
                      ha='center', va='bottom', fontsize=7)
    axis.set_yscale('log')
    axis.set_xlabel('number of parameters p')
    axis.set_ylabel(('validation' if criterion == 'validation' else 'estimation')
                    + ' loss [rad²]')
    axis.set_title('ARX structure selection (labels: na, nb, d)')
    axis.grid(alpha=0.3, which='both')
    axis.legend(fontsize=8)
    figure.savefig(path, dpi=110)


def _write_report(directory: Path, document: dict, fits: list[StructureFit], criterion: str,
                  chosen: StructureFit) -> None:
    """Write both files into a staging folder beside ``directory``, then move them in."""
    directory.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f'.{directory.name}.', dir=directory.parent))
    try:
        (staging / STRUCTURE_REPORT_FILES[0]).write_text(
            json.dumps(document, indent=2, allow_nan=False) + '\n')
        _plot(staging / STRUCTURE_REPORT_FILES[1], fits, criterion, chosen)
        for name in STRUCTURE_REPORT_FILES:
            os.replace(staging / name, directory / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def structure_main(argv: Sequence[str], stdout: TextIO | None = None,
                   stderr: TextIO | None = None) -> int:
    """``pam_identify structure BAG ...``; returns the exit code."""
    stdout = stdout or sys.stdout
    stderr = stderr or sys.stderr
    args = build_structure_parser().parse_args(argv)
    criterion = args.criterion or ('validation' if args.validate else 'mdl')
    read = {name: getattr(args, name) for name in DATA_OPTIONS}
    offset = args.integrator if args.offset is None else args.offset
    try:
        if criterion == 'validation' and args.validate is None:
            raise IdentificationError('--criterion validation needs --validate BAG2')
        if args.report_dir is not None and args.report_dir.exists() \
                and not args.report_dir.is_dir():
            raise IdentificationError(f'{args.report_dir}: exists and is not a directory')
        grid = StructureGrid(args.max_na, args.max_nb, args.max_delay, args.integrator, offset)
        data, validation = read_bags(args.bag, args.validate, **read)
        fits = scan_structures(
            data.u, data.y, grid, sample_time=data.sample_time,
            validation=None if validation is None else (validation.u, validation.y))
    except (BagError, IdentificationError) as err:
        print(f'{PROG} structure: error: {one_line(str(err))}', file=stderr)
        return EXIT_BAD_INPUT
    chosen = best_structure(fits, criterion)
    command = _command(args, chosen, grid)
    print(f'{data.path}: {data.samples} samples, Ts = {data.sample_time * 1e3:.4g} ms; '
          f'{len(fits)} structures (na 1..{grid.max_na}, nb 1..{grid.max_nb}, '
          f'd 0..{grid.max_delay}{", integrator" if grid.integrator else ""}), '
          f'{fits[0].samples} rows each; the best {min(args.top, len(fits))} by {criterion}:',
          file=stdout)
    _print_table(stdout, fits, criterion, args.top)
    print(f'chosen by {criterion}: na={chosen.model.na}, nb={chosen.model.nb}, '
          f'd={chosen.model.delay}; identify it with:\n  {command}', file=stdout)
    edges = [name for name, value, edge in (
        ('na', chosen.model.na, grid.max_na), ('nb', chosen.model.nb, grid.max_nb),
        ('d', chosen.model.delay, grid.max_delay)) if value == edge and edge > 0]
    if edges:
        print(f'note: {", ".join(edges)} at the edge of the grid: the criterion may fall further '
              f'beyond it (--max-na, --max-nb, --max-delay); a higher order also whitens what an '
              'ARX model cannot explain (see the residual tests of pam_identify --report-dir)',
              file=stdout)
    if args.report_dir is not None:
        document = {'bag': str(data.path), 'validation_bag': str(args.validate)
                    if args.validate else None, 'samples': data.samples,
                    'sample_time': data.sample_time, 'rows': fits[0].samples,
                    'grid': {'max_na': grid.max_na, 'max_nb': grid.max_nb,
                             'max_delay': grid.max_delay, 'integrator': grid.integrator,
                             'offset': grid.offset},
                    'criterion': criterion, 'chosen': _fit_entry(chosen), 'command': command,
                    'structures': [_fit_entry(fit) for fit in fits]}
        try:
            _write_report(args.report_dir, document, fits, criterion, chosen)
        except (OSError, ValueError) as err:
            print(f'{PROG} structure: error: could not write the report: '
                  f'{one_line(str(err))}', file=stderr)
            return EXIT_FAILURE
        print(f'report written to {args.report_dir}', file=stdout)
    return EXIT_OK
