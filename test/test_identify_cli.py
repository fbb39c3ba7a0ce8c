"""Tests of the ``pam_identify`` CLI: end to end on synthetic ARX bags, outputs, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from pam_identify import cli
from pam_identify.arx import ArxModel
from pam_identify.model_file import load_model
from test_bag_io import BAD_BAGS, STORAGES, write_bag

TRUTH = ArxModel(a=(-1.6, 0.68), b=(0.004, 0.012), delay=1, sample_time=0.01)
SCRIPT = Path(sys.executable).parent / 'pam_identify'
FAST_GA = ['--generations', '12', '--population', '40', '--quiet']


def arx_bag(path: Path, storage: str = 'mcap', n: int = 1000, seed: int = 4,
            noise: float = 2e-5) -> Path:
    """Write a lockstep-like bag of TRUTH driven by a 50 ms PRBS, white equation noise [rad]."""
    rng = np.random.default_rng(seed)
    u = np.where(rng.integers(0, 2, n // 5).repeat(5) > 0, 0.2, -0.2)
    y = TRUTH.simulate(u) + signal.lfilter([1.0], TRUTH.a_polynomial(), rng.normal(0, noise, n))
    times = 1_000_000_000 + 10_000_000 * np.arange(n)
    # the command u(k) is logged 0.2 ms after the sample y(k) it answers
    return write_bag(path, storage, out_times_ns=times, positions=y,
                     in_times_ns=times + 200_000, voltages=u + 5.0)


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp('cli_bags')
    return {'train': arx_bag(root / 'train'), 'validate': arx_bag(root / 'val', 'sqlite3',
                                                                  seed=5)}


def test_least_squares_recovers_the_model_and_writes_a_params_file(
        bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / 'model.yaml'
    assert cli.main([str(bags['train']), '--method', 'ls', '--out', str(out)]) == 0
    model = load_model(out)
    np.testing.assert_allclose(model.a, TRUTH.a, atol=0.01)
    np.testing.assert_allclose(model.b, TRUTH.b, rtol=0.05)
    assert model.delay == 1 and model.sample_time == pytest.approx(0.01)
    assert model.input_offset == 5.0 and model.output_unit == 'rad'
    assert model.covariance is not None and model.covariance.shape == (4, 4)
    assert np.all(np.linalg.eigvalsh(model.covariance) > 0)
    # σ² of the equation error: the bag's white noise, 2e-5 rad std
    assert model.noise_variance == pytest.approx(2e-5 ** 2, rel=0.15)
    summary = capsys.readouterr().out
    assert 'ls: a = [' in summary and f'model (ls) written to {out}' in summary
    # readable by the other users who run the nodes (save_model's 0644, not mkstemp's 0600)
    assert out.stat().st_mode & 0o777 == 0o644
    assert [item.name for item in tmp_path.iterdir()] == ['model.yaml']   # no temporary left


def test_all_methods_report_and_validation(bags: dict[str, Path], tmp_path: Path) -> None:
    report, out = tmp_path / 'report', tmp_path / 'model.yaml'
    code = cli.main([str(bags['train']), '--method', 'all', '--report-dir', str(report),
                     '--validate', str(bags['validate']), '--out', str(out), *FAST_GA])
    assert code == 0
    document = json.loads((report / 'identification.json').read_text())
    assert set(document['methods']) == {'ls', 'ga', 'mga'}
    assert document['samples'] == 1000 and document['output_unit'] == 'rad'
    assert document['sample_time'] == pytest.approx(0.01)
    for entry in document['methods'].values():
        assert entry['criterion'] == 'simulation'
        assert {'a', 'b', 'delay', 'fitness', 'mse', 'evaluations', 'generations',
                'seconds'} <= set(entry)
    # σ² of the one-step error: LS's is the least, the bag's 2e-5 rad noise squared
    variances = {m: e['noise_variance'] for m, e in document['methods'].items()}
    assert variances['ls'] == pytest.approx(2e-5 ** 2, rel=0.15)
    assert min(variances, key=variances.get) == 'ls', variances
    # LS is unbiased under equation noise: it predicts the validation bag almost perfectly
    assert document['methods']['ls']['validation_fit_percent'] > 95
    # and leaves a white one-step error, independent of the input, on both bags (resid)
    for key in ('residual_tests', 'validation_residual_tests'):
        tests = document['methods']['ls'][key]
        assert tests['ljung_box_p'] > 1e-3, (key, tests['ljung_box_p'])
        assert tests['autocorrelation_outside'] <= 3 and tests['cross_correlation_outside'] <= 3
    assert '## Residual tests' in (report / 'identification.md').read_text()
    for name in (*cli_report_files(), 'validation.png'):
        assert (report / name).stat().st_size > 0, name
    # --out holds the method with the highest fitness, and the JSON says which
    chosen = document['model_file_method']
    best = max(document['methods'], key=lambda m: document['methods'][m]['fitness'])
    assert chosen == best
    assert load_model(out).a == pytest.approx(document['methods'][chosen]['a'])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith('.')]  # no temp leftovers


def cli_report_files() -> tuple[str, ...]:
    from pam_identify.report import REPORT_FILES
    return REPORT_FILES


def test_rerun_replaces_the_report(bags: dict[str, Path], tmp_path: Path) -> None:
    report = tmp_path / 'report'
    common = [str(bags['train']), '--method', 'ls', '--report-dir', str(report)]
    assert cli.main([*common, '--validate', str(bags['validate'])]) == 0
    assert (report / 'validation.png').exists()
    (report / 'notes.txt').write_text('mine\n')
    assert cli.main([*common, '--delay', '0']) == 0
    # the former run's validation figure is gone, its JSON replaced, foreign files kept
    assert not (report / 'validation.png').exists() and (report / 'notes.txt').exists()
    document = json.loads((report / 'identification.json').read_text())
    assert document['methods']['ls']['delay'] == 0 and 'validation' not in document
    assert [p.name for p in tmp_path.iterdir()] == ['report']


def test_least_squares_is_optimal_for_prediction(bags: dict[str, Path],
                                                 capsys: pytest.CaptureFixture) -> None:
    assert cli.main([str(bags['train']), '--method', 'all', '--criterion', 'prediction',
                     *FAST_GA]) == 0
    found = re.findall(r'^ *(\w+): .* prediction MSE ([0-9.e+-]+) rad²', capsys.readouterr().out,
                       re.MULTILINE)
    mse = {name: float(value) for name, value in found}
    assert set(mse) == {'ls', 'ga', 'mga'}
    # least squares minimises exactly the one-step error over the same window, at every delay
    # (the summary prints 4 significant digits)
    assert mse['ls'] <= min(mse['ga'], mse['mga']) * (1 + 1e-3)


def test_progress_per_generation_on_stderr(bags: dict[str, Path],
                                           capsys: pytest.CaptureFixture) -> None:
    code = cli.main([str(bags['train']), '--method', 'mga', '--generations', '5',
                     '--population', '30', '--delay', '1'])
    assert code == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if 'generation' in line]
    assert len(lines) >= 5 and lines[0].startswith('pam_identify: mga generation 1: best fitness')


def test_params_file_loads_into_a_node(bags: dict[str, Path], tmp_path: Path) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    out = tmp_path / 'model.yaml'
    assert cli.main([str(bags['train']), '--method', 'ls', '--out', str(out)]) == 0
    model = load_model(out)
    context = Context()
    rclpy.init(args=['--ros-args', '--params-file', str(out)], context=context)
    try:
        node = Node('mrls_estimator', context=context, allow_undeclared_parameters=True,
                    automatically_declare_parameters_from_overrides=True)
        try:
            assert node.get_parameter('model.a').value == pytest.approx(model.a)
            assert node.get_parameter('model.b').value == pytest.approx(model.b)
            assert node.get_parameter('model.delay').value == 1
            assert node.get_parameter('model.integrator').value is False
            assert len(node.get_parameter('model.covariance').value) == 16
            assert node.get_parameter('model.noise_variance').value == pytest.approx(
                model.noise_variance)
        finally:
            node.destroy_node()
        # and into the project's estimator, which starts its recursion from it
        from pam_control.estimator_node import MrlsEstimatorNode

        estimator = MrlsEstimatorNode(context=context)
        try:
            start = estimator.estimator.model
            assert start.a == pytest.approx(model.a) and start.b == pytest.approx(model.b)
            assert start.delay == model.delay and start.sample_time == model.sample_time
            # C0 = covariance / noise_variance, the unnormalised (ΦᵀΦ)⁻¹ of eqs. 13-15
            np.testing.assert_allclose(estimator.estimator.covariance,
                                       model.covariance / model.noise_variance, rtol=1e-9)
        finally:
            estimator.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_help_explains_every_flag() -> None:
    text = cli.build_parser().format_help()
    for flag in ('--method', '--criterion', '--na', '--nb', '--integrator', '--delay', '--seed',
                 '--input-topic', '--output-topic', '--joint', '--validate', '--out',
                 '--report-dir', '--generations', '--quiet'):
        assert flag in text
    assert 'A(q^-1) y(k) = q^-d B(q^-1) u(k) + c' in text and '[rad]' in text


@pytest.mark.parametrize('args, message', [
    ([], 'the following arguments are required: BAG'),
    (['bag', '--na', '0'], "argument --na: expected a positive integer, got 0"),
    (['reindex'], 'the following arguments are required: BAG'),
])
def test_usage_errors_are_one_line(args: list[str], message: str,
                                   capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main(args)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('pam_identify') and message in lines[0], lines


# -- bad input: exit 2, one line, no traceback, nothing written -------------------------------
SUBPROCESS_CASES = {('missing path', 'mcap'), ('corrupted', 'sqlite3'), ('NaN position', 'mcap')}


def _run(args: list[str], subprocess_run: bool,
         capsys: pytest.CaptureFixture) -> tuple[int, str]:
    if subprocess_run:
        done = subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=60)
        return done.returncode, done.stderr
    code = cli.main(args)
    return code, capsys.readouterr().err


@pytest.mark.parametrize('storage', STORAGES)
@pytest.mark.parametrize('case', BAD_BAGS)
def test_bad_bag_exits_2_with_one_line_and_writes_nothing(
        tmp_path: Path, storage: str, case: str, capsys: pytest.CaptureFixture) -> None:
    make, message = BAD_BAGS[case]
    bag = make(tmp_path / 'bag', storage)
    outputs = tmp_path / 'outputs'
    outputs.mkdir()
    code, stderr = _run([str(bag), '--method', 'all', '--out', str(outputs / 'model.yaml'),
                         '--report-dir', str(outputs / 'report'), *FAST_GA],
                        (case, storage) in SUBPROCESS_CASES, capsys)
    assert code == 2
    assert 'Traceback' not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('pam_identify: error: '), stderr
    assert re.search(message, lines[0]), lines[0]
    assert list(outputs.iterdir()) == []


@pytest.mark.parametrize('args, message', [
    (['--out', '{tmp}/missing/model.yaml'], 'missing does not exist'),
    (['--report-dir', '{tmp}/missing/report'], 'missing does not exist'),
    (['--validate', '{tmp}/nowhere'], 'no such file'),
    (['--joint', 'elbow'], "joint 'elbow' not in JointState message 1"),
    (['--input-topic', 'valve_applied'], r"topic 'valve_applied' not in the bag; topics: "
                                         r'/joint_states .*, /valve_command'),
    (['--method', 'ga', '--population', '3'], 'population_size'),
])
def test_bad_options_exit_2(bags: dict[str, Path], tmp_path: Path, args: list[str],
                            message: str, capsys: pytest.CaptureFixture) -> None:
    args = [a.format(tmp=tmp_path) for a in args]
    before = set(tmp_path.iterdir())
    assert cli.main([str(bags['train']), *args, '--quiet']) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and re.search(message, lines[0]), lines
    assert set(tmp_path.iterdir()) == before


@pytest.mark.parametrize('args', [['--delay', '9'], ['--na', '0'], ['--method', 'rls']])
def test_bad_arguments_are_refused_by_the_parser(bags: dict[str, Path], args: list[str],
                                                 capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main([str(bags['train']), *args])
    assert info.value.code == 2
    assert 'pam_identify: error: argument' in capsys.readouterr().err
