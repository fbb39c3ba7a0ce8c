"""Tests of the ARX structure selection: ``pam_identify.structure``, ``pam_identify structure``."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from pam_identify import cli
from pam_identify.arx import ArxModel
from pam_identify.model_file import load_model
from pam_identify.objective import IdentificationError
from pam_identify.structure import StructureGrid, best_structure, scan_structures
from test_bag_io import write_bag

# b1 well away from 0, so the delay is sharp; the poles of a lightly damped 2nd-order joint
TRUTH = ArxModel(a=(-1.6, 0.68), b=(0.02, 0.012), delay=3, sample_time=0.01)
SCRIPT = Path(sys.executable).parent / 'pam_identify'


def covers_true_lags(model: ArxModel) -> bool:
    """Whether the input lags d+1..d+nb of ``model`` hold TRUTH's (4 and 5) and na >= 2."""
    return model.delay + 1 <= 4 and model.delay + model.nb >= 5 and model.na >= 2


def equation_noise_data(model: ArxModel, seed: int, samples: int = 3000, noise: float = 2e-4,
                        amplitude: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """
    Make ``(u, y)``: a random ±``amplitude`` binary input, ``model``'s output, equation noise.

    The input's bits are 5 samples long; the noise is white in ``A y = q^-d B u + e``.
    """
    rng = np.random.default_rng(seed)
    u = np.where(rng.integers(0, 2, samples // 5).repeat(5) > 0, amplitude, -amplitude)
    e = signal.lfilter([1.0], model.full_a_polynomial(), rng.normal(0.0, noise, samples))
    return u, model.simulate(u) + e


@pytest.mark.parametrize('criterion', ['mdl', 'aic', 'fpe', 'validation'])
def test_every_criterion_finds_the_true_structure(criterion: str) -> None:
    u, y = equation_noise_data(TRUTH, seed=1)
    fits = scan_structures(u, y, StructureGrid(max_na=4, max_nb=4),
                           validation=equation_noise_data(TRUTH, seed=2))
    assert len(fits) == 4 * 4 * 8
    chosen = best_structure(fits, criterion).model
    if criterion == 'mdl':   # the consistent criterion: exactly the truth
        assert (chosen.na, chosen.nb, chosen.delay) == (2, 2, 3)
        np.testing.assert_allclose(chosen.a, TRUTH.a, atol=0.01)
        np.testing.assert_allclose(chosen.b, TRUTH.b, rtol=0.05)
    else:                    # AIC, FPE and cross-validation may overfit, never underfit
        assert covers_true_lags(chosen), chosen


def test_losses_and_criteria_are_consistent() -> None:
    u, y = equation_noise_data(TRUTH, seed=3)
    fits = scan_structures(u, y, StructureGrid(max_na=3, max_nb=3, max_delay=4))
    rows = {fit.samples for fit in fits}
    assert len(rows) == 1                                   # every fit on the same rows
    by_key = {(f.model.na, f.model.nb, f.model.delay): f for f in fits}
    # nested structures: more parameters never raise the least-squares loss
    for (na, nb, d), fit in by_key.items():
        for bigger in ((na + 1, nb, d), (na, nb + 1, d)):
            if bigger in by_key:
                assert by_key[bigger].loss <= fit.loss * (1 + 1e-9)
    true_fit = by_key[(2, 2, 3)]
    assert true_fit.loss == pytest.approx(2e-4 ** 2, rel=0.1)   # the noise variance
    for fit in fits:     # every penalty grows with p: above the loss, in order
        assert fit.loss < fit.fpe and fit.loss < fit.mdl
        assert fit.aic == pytest.approx(np.log(fit.loss) + 2 * fit.parameters / fit.samples)
    # a structure that misses one of the true lags costs far more than the noise
    assert all(f.loss > true_fit.loss * 1.5 for f in fits if not covers_true_lags(f.model))
    assert all(f.loss <= true_fit.loss for f in fits if covers_true_lags(f.model))


def test_integrator_form_is_found_on_an_integrating_plant() -> None:
    joint = ArxModel(a=(-0.8,), b=(0.003, 0.002), delay=1, integrator=True, sample_time=0.01)
    u, y = equation_noise_data(joint, seed=4, noise=1e-5)
    fits = scan_structures(u, y, StructureGrid(max_na=3, max_nb=3, max_delay=3,
                                               integrator=True))
    chosen = best_structure(fits, 'mdl').model
    assert chosen.integrator and (chosen.na, chosen.nb, chosen.delay) == (1, 2, 1)
    np.testing.assert_allclose(chosen.a, joint.a, atol=0.02)


@pytest.mark.parametrize('kwargs, message', [
    ({'max_na': 0}, 'max_na must be an integer in 1..10'),
    ({'max_nb': 11}, 'max_nb must be an integer in 1..10'),
    ({'max_delay': 8}, 'max_delay must be an integer in 0..7'),
    ({'max_na': True}, 'max_na must be an integer'),
])
def test_grid_refuses_bad_bounds(kwargs: dict, message: str) -> None:
    with pytest.raises(IdentificationError, match=message):
        StructureGrid(**kwargs)


def test_bad_data_is_refused() -> None:
    u, y = equation_noise_data(TRUTH, seed=5, samples=200)
    with pytest.raises(IdentificationError, match='need more than'):
        scan_structures(u[:20], y[:20], StructureGrid())
    y_bad = y.copy()
    y_bad[50] = np.nan
    with pytest.raises(IdentificationError, match='finite'):
        scan_structures(u, y_bad, StructureGrid())
    with pytest.raises(IdentificationError, match='no structure'):
        scan_structures(np.zeros(200), y, StructureGrid())      # no excitation at all
    fits = scan_structures(u, y, StructureGrid(max_na=2, max_nb=2, max_delay=1))
    with pytest.raises(IdentificationError, match='needs validation data'):
        best_structure(fits, 'validation')
    with pytest.raises(IdentificationError, match='criterion must be one of'):
        best_structure(fits, 'bic')
    with pytest.raises(IdentificationError, match='no structure fitted'):
        best_structure([], 'mdl')
    with pytest.raises(IdentificationError, match='validation data: need more than'):
        scan_structures(u, y, StructureGrid(max_na=2, max_nb=2, max_delay=1),
                        validation=(u[:10], y[:10]))


# -- the CLI on rosbag2 bags -------------------------------------------------------------------
def structure_bag(path: Path, seed: int, storage: str = 'mcap') -> Path:
    """Write a lockstep-like bag of TRUTH (u around 5 V, logged 0.2 ms after each sample)."""
    u, y = equation_noise_data(TRUTH, seed=seed, samples=2000, noise=1e-4, amplitude=0.2)
    times = 1_000_000_000 + 10_000_000 * np.arange(u.size)
    # y(k) at t_k answers u(k - 1): the command logged right after the sample it answers
    return write_bag(path, storage, out_times_ns=times, positions=y,
                     in_times_ns=times + 200_000, voltages=u + 5.0)


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('structure_bags')
    return {'train': structure_bag(root / 'train', seed=6),
            'validate': structure_bag(root / 'validate', seed=7, storage='sqlite3')}


def test_cli_chooses_reports_and_prints_the_next_command(
        bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    report = tmp_path / 'report'
    assert cli.main(['structure', str(bags['train']), '--max-na', '3', '--max-nb', '3',
                     '--report-dir', str(report), '--top', '4']) == 0
    out = capsys.readouterr().out
    assert 'the best 4 by mdl' in out and 'chosen by mdl: na=2, nb=2, d=3' in out
    command = f'pam_identify {bags["train"]} --method ls --na 2 --nb 2 --delay 3'
    assert out.rstrip().splitlines()[-2].strip() == command
    table = [line for line in out.splitlines() if line[:3].strip().isdigit()]
    assert len(table) == 4 and table[0].split()[:3] == ['2', '2', '3']
    document = json.loads((report / 'structure.json').read_text())
    assert document['criterion'] == 'mdl' and document['command'] == command
    assert len(document['structures']) == 3 * 3 * 8 and document['rows'] == 2000 - 10
    assert (document['chosen']['na'], document['chosen']['nb'],
            document['chosen']['delay']) == (2, 2, 3)
    assert (report / 'structure.png').stat().st_size > 10_000
    assert all(entry['c'] == 0.0 for entry in document['structures'])      # no offset term
    # the printed command identifies the same model
    model_file = tmp_path / 'model.yaml'
    assert cli.main([*command.split()[1:], '--out', str(model_file)]) == 0
    model = load_model(model_file)
    assert (model.na, model.nb, model.delay) == (2, 2, 3)
    np.testing.assert_allclose(model.a, TRUTH.a, atol=0.01)


def test_cli_validation_bag_is_the_default_criterion_with_validate(
        bags: dict[str, Path], capsys: pytest.CaptureFixture) -> None:
    assert cli.main(['structure', str(bags['train']), '--validate', str(bags['validate']),
                     '--max-na', '3', '--max-nb', '3', '--max-delay', '4']) == 0
    out = capsys.readouterr().out
    assert 'by validation' in out and 'validation' in out.splitlines()[1]
    chosen = next(line for line in out.splitlines() if line.startswith('chosen by'))
    na, nb, d = (int(word.split('=')[1].rstrip(';,')) for word in chosen.split()[3:6])
    assert covers_true_lags(ArxModel(a=(0.0,) * na, b=(0.0,) * nb, delay=d)), chosen


def test_cli_command_keeps_the_data_options_and_quotes_the_path(
        bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spaced = tmp_path / 'my bag'
    spaced.symlink_to(bags['train'], target_is_directory=True)
    assert cli.main(['structure', str(spaced), '--max-na', '2', '--max-nb', '2',
                     '--max-delay', '3', '--input-topic', 'valve_command',
                     '--input-offset', '4.5', '--validate', str(bags['validate'])]) == 0
    out = capsys.readouterr().out
    command = out.splitlines()[out.splitlines().index(next(
        line for line in out.splitlines() if line.startswith('chosen by'))) + 1].strip()
    words = shlex.split(command)
    assert words[1] == str(spaced) and words[words.index('--input-offset') + 1] == '4.5'
    assert words[words.index('--validate') + 1] == str(bags['validate'])
    assert '--input-topic' not in words             # its default: not repeated
    # the chosen d = 3 is the grid's edge: a note says so
    assert re.search(r'note: (na, nb, )?d at the edge of the grid', out), out
    assert cli.main([*words[1:], '--quiet']) == 0   # and the command runs as printed


@pytest.mark.parametrize('args, message', [
    (['--criterion', 'validation'], '--criterion validation needs --validate BAG2'),
    (['--max-na', '11'], "argument --max-na: expected 1..10, got 11"),
    (['--max-delay', 'x'], "argument --max-delay: expected an integer, got 'x'"),
    (['--output-topic', 'nothing'], 'nothing'),
])
def test_cli_bad_input_is_one_line_and_exit_2(bags: dict[str, Path], args: list[str],
                                              message: str, tmp_path: Path) -> None:
    report = tmp_path / 'report'
    result = subprocess.run([str(SCRIPT), 'structure', str(bags['train']), *args,
                             '--report-dir', str(report)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith('pam_identify structure: error: '), result.stderr
    assert message in lines[-1]
    assert not report.exists()


def test_cli_help_names_the_criteria() -> None:
    result = subprocess.run([str(SCRIPT), 'structure', '--help'], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0
    for text in ('arxstruc', 'FPE', 'AIC', 'MDL', '--validate', '--integrator', '--max-delay',
                 '--input-topic', 'structure.json'):
        assert text in result.stdout
