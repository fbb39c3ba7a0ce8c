"""The whole loop in one process (issue 4's integration test) and the pam_experiment CLI."""

from __future__ import annotations

import gc
import io
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pam_control.experiment import _progress_printer, experiment, run_law, run_scenario
from pam_control.scenario import find_scenario, load_scenario, shipped_model_file
from pam_identify.model_file import load_model, model_from_parameters

pytestmark = pytest.mark.ros


def _scenario(tmp_path, name='short_step', duration=3.0, **extra):
    body = {'name': name, 'description': 'step to 10 deg at 0.5 s', 'duration': duration,
            'seed': 3, 'law': 'pid',
            'trajectory': {'mode': 'step', 'step_time': 0.5, 'step_height': math.radians(10)}}
    body.update(extra)
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({'scenario': body}))
    return path


def test_full_loop_tracks_and_same_seed_same_trajectory(tmp_path):
    scenario = load_scenario(_scenario(tmp_path))
    first = run_scenario(scenario, 'pid', output_dir=tmp_path / 'first')
    progress: list[float] = []
    second = run_scenario(scenario, 'pid', record_bag=False, progress=progress.append)
    assert progress == [1.0, 2.0, 3.0]                    # every simulated second
    assert gc.get_freeze_count() == 0                     # the run froze, then unfroze
    other_seed = run_scenario(scenario, 'pid', seed=4, record_bag=False)
    assert first.metrics.samples == second.metrics.samples == 300
    np.testing.assert_allclose(first.series.time, np.arange(300) * 0.01, atol=1e-12)
    # bit-identical angle and voltage series for the same seed; the noise differs with another
    assert np.array_equal(first.series.angle, second.series.angle)
    assert np.array_equal(first.series.voltage, second.series.voltage)
    assert not np.array_equal(first.series.angle, other_seed.series.angle)
    # it tracks: moved to the step, bounded error, no divergence, valve not railed
    metrics = first.metrics
    assert not metrics.diverged and metrics.nonfinite_samples == 0
    assert math.degrees(metrics.max_error) <= 10.5
    assert math.degrees(metrics.final_error) < 1.0
    assert metrics.saturation_fraction < 0.2
    assert first.series.parameters.shape[0] >= 300 and 'b1' in first.series.parameter_names
    # the bag holds the run
    from rosbags.highlevel import AnyReader
    with AnyReader([first.bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        stamps = {}
        for topic in ('/joint_states', '/reference'):
            connections = [c for c in reader.connections if c.topic == topic]
            stamps[topic] = [round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / 0.01)
                             for m in (reader.deserialize(raw, c.msgtype)
                                       for c, _, raw in reader.messages(connections))]
    assert counts['/valve_applied'] == 300 and counts['/arx_params'] == 301
    assert counts['/ground_truth/joint_states'] == 301
    # the figures again on the simulated joint's true angle: within a count of the reading's
    truth = first.true_metrics
    assert truth is not None and truth.samples == 300 and not truth.diverged
    assert abs(math.degrees(truth.rms_error - metrics.rms_error)) < 0.1
    assert truth.rms_error != metrics.rms_error
    assert first.summary()['true_angle']['steps'][0]['time_s'] == 0.5
    assert stamps['/joint_states'] == list(range(301))
    # one reference per sample, in order, stamped on the sample grid
    references = stamps['/reference']
    assert references == list(range(references[0], references[-1] + 1))
    assert references[0] <= 1 and references[-1] >= 299


def _identified_model():
    """Least squares on a 20 s PRBS run of the plant core, the model form the demo uses."""
    from pam_control.trajectory import PrbsExcitation, TrajectoryConfig
    from pam_identify.identification import identify
    from pam_sim.plant import PamJointParams, PamJointPlant

    plant = PamJointPlant(PamJointParams(), seed=1)
    excitation = PrbsExcitation(TrajectoryConfig(mode='prbs'))
    u = excitation.voltage(np.arange(2000) * 0.01) - 5.0
    y = [plant.reset().position] + [plant.step(5.0 + v).position for v in u[:-1]]
    return identify('ls', u, np.array(y), na=3, nb=3, integrator=True, refine=False).model


def test_adaptive_gpc_loop_is_deterministic(tmp_path):
    scenario = load_scenario(_scenario(tmp_path, law='gpc'))
    model = _identified_model()
    runs = [run_scenario(scenario, 'gpc', model=model, record_bag=False) for _ in range(2)]
    first, second = runs
    assert np.array_equal(first.series.angle, second.series.angle)
    assert np.array_equal(first.series.parameters, second.series.parameters)
    # the estimate moved (the loop is adaptive) and the loop tracks the step
    assert np.ptp(first.series.parameters, axis=0).max() > 0
    assert not first.metrics.diverged and not first.fallback_used
    assert math.degrees(first.metrics.final_error) < 0.5
    assert first.metrics.steps[0].overshoot_percent < 10.0


def test_mvc_literal_cancels_the_zero_mvc_refuses(tmp_path):
    """
    The strict paper MVC beside the refusing mvc on a non-minimum-phase model.

    The paper's law taken literally (mvc.mvc_strict) beside mvc's refusal, on a fixed model
    whose B has a zero outside the unit circle (|z| = 1.09, like the demo's fit).
    """
    from pam_identify.arx import ArxModel

    model = ArxModel(a=(-0.955, -0.464, 0.483), b=(0.00192, 0.0014, 0.00227), delay=1,
                     integrator=True)
    scenario = load_scenario(_scenario(tmp_path, duration=1.5))
    refusing, literal = (run_scenario(scenario, law, model=model, record_bag=False,
                                      controller_overrides={'adaptive': False})
                         for law in ('mvc', 'mvc_literal'))
    assert literal.law == 'mvc_literal' and refusing.law == 'mvc'
    assert refusing.fallback_used and refusing.fallback_fraction > 0.9
    assert refusing.metrics.saturation_fraction == 0.0
    assert not literal.fallback_used and literal.fallback_fraction == 0.0
    assert literal.metrics.saturation_fraction > 0.5


def test_open_loop_prbs_run(tmp_path):
    path = _scenario(tmp_path, name='short_prbs', duration=2.0, law='',
                     trajectory={'mode': 'prbs', 'prbs_seed': 2})
    result = run_scenario(load_scenario(path), record_bag=False)
    assert result.law == 'open_loop' and not result.metrics.diverged
    assert set(np.round(result.series.voltage, 6)) == {4.8, 5.2}
    assert result.series.parameters.size == 0
    # the CLI's line says what the joint and valve did, not a tracking error nothing tracked
    out = io.StringIO()
    assert experiment([str(path), '--no-bag', '--output', str(tmp_path / 'out')], out=out) == 0
    [line] = [text for text in out.getvalue().splitlines() if text.startswith('short_prbs')]
    assert 'open loop, angle ' in line and 'valve 4.80 .. 5.20 V' in line and 'RMS' not in line


def test_progress_lines_name_what_runs(tmp_path, capsys):
    # prbs_identification runs open loop, into <output>/prbs_identification/open_loop, but its
    # progress lines said [gpc] (its law is '', so the default law's name was shown).
    prbs = find_scenario('prbs_identification')
    step = load_scenario(_scenario(tmp_path))
    for scenario, law in ((prbs, None), (prbs, 'pid'), (step, None), (step, 'gpc')):
        _progress_printer(scenario, law, every=0.0)(1.0)
    assert capsys.readouterr().err.splitlines() == [
        f'prbs_identification [open_loop]: t = 1 s of {prbs.duration:g} s',
        f'prbs_identification [open_loop]: t = 1 s of {prbs.duration:g} s',
        'short_step [pid]: t = 1 s of 3 s', 'short_step [gpc]: t = 1 s of 3 s']
    assert run_law(prbs, 'pid') == 'open_loop' and run_law(step, None) == 'pid'


def test_cli_compare_writes_metrics_and_plots(tmp_path):
    path = _scenario(tmp_path, duration=1.5)
    out = io.StringIO()
    code = experiment([str(path), '--compare', 'pid,gpc', '--no-bag', '--output',
                       str(tmp_path / 'out')], out=out)
    assert code == 0, out.getvalue()
    document = json.loads((tmp_path / 'out' / 'metrics.json').read_text())
    laws = document['scenarios']['short_step']['laws']
    assert set(laws) == {'pid', 'gpc'}
    for summary in laws.values():
        assert {'rms_error_deg', 'max_error_deg', 'steps', 'disturbances', 'fallback_used',
                'diverged', 'effort_rms_v'} <= set(summary)
        assert summary['steps'][0]['to_deg'] == pytest.approx(10.0)
        truth = summary['true_angle']       # the same figures on ground_truth/joint_states
        assert truth['steps'][0]['to_deg'] == pytest.approx(10.0)
        assert truth['rms_error_deg'] == pytest.approx(summary['rms_error_deg'], abs=0.1)
    for name in ('pid/run.png', 'gpc/run.png', 'compare.png', 'holding.png'):
        assert (tmp_path / 'out' / 'short_step' / name).stat().st_size > 10_000
    assert '| short_step | gpc |' in out.getvalue() and '| s.s. true [deg] |' in out.getvalue()
    # no --model: the simulated joint's shipped model, named, and recorded with the figures
    shipped = load_model(shipped_model_file())
    assert shipped.integrator and shipped.na == 3
    assert f'initial model: {shipped_model_file()}' in out.getvalue()
    for summary in laws.values():            # the model file's keys: the same start again
        assert model_from_parameters(summary['initial_model']) == shipped


@pytest.mark.parametrize('arguments, message', [
    (['no_such_scenario'], 'no scenario'),
    (['ladder', '--compare', 'pid,lqr'], '--compare'),
    (['ladder', '--model', '/nonexistent/model.yaml'], 'model'),
    (['ladder', '--law', 'lqr'], 'invalid choice'),
    (['ladder', '--law', 'gpc', '--compare', 'gpc,pid'], 'not allowed with'),
    (['ladder', '--timeout', '0'], '--timeout'),
])
def test_cli_errors_one_line_exit_2(tmp_path, capsys, arguments, message):
    argparse_error = message in ('invalid choice', 'not allowed with')
    with pytest.raises(SystemExit) if argparse_error else _nothing():
        code = experiment(arguments + ['--output', str(tmp_path / 'out')])
        assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('pam_experiment: error:')
    assert message in lines[0]
    assert not (tmp_path / 'out' / 'metrics.json').exists()


@pytest.mark.parametrize('option', ['--model', None])
def test_malformed_yaml_is_one_line_naming_file_and_place(tmp_path, capsys, option):
    # A malformed --model printed PyYAML's 8-line message; a binary file a traceback.
    bad = tmp_path / 'bad.yaml'
    bad.write_text('model:\n  a: [1, 2\n  b: {\n')
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'\x89PNG\r\n')
    what = 'model file' if option else 'scenario'
    for path, problem in (
            (bad, "not valid YAML: line 3, column 4: expected ',' or ']', but got ':' (while "
                  'parsing a flow sequence from line 2, column 6)'),
            (binary, 'not a text file (byte 0 is not UTF-8)')):
        arguments = ['ladder', option, str(path)] if option else [str(path)]
        assert experiment(arguments + ['--output', str(tmp_path / 'out')]) == 2
        assert capsys.readouterr().err.splitlines() == [
            f'pam_experiment: error: {what} {path}: {problem}']


def test_node_refusing_a_parameter_is_one_line(tmp_path, capsys):
    path = _scenario(tmp_path, duration=1.0, estimator={'forgetting_factor': 7.0})
    assert experiment([str(path), '--no-bag', '--output', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'mrls_estimator refused its parameters' in err[0]


def test_a_scenario_key_no_node_declares_is_one_line(tmp_path, capsys):
    path = _scenario(tmp_path, duration=1.0, estimator={'forgeting': 'fixed'})
    assert experiment([str(path), '--no-bag', '--output', str(tmp_path / 'out')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pam_experiment: error: short_step: parameter 'forgeting' is not one of "
                   "mrls_estimator's and is ignored (did you mean 'forgetting'?)"]


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly_with_a_complete_bag(tmp_path, ros_subprocess_env, sig):
    script = Path(sys.executable).parent / 'pam_experiment'
    output = tmp_path / 'out'
    stderr = tmp_path / 'stderr'
    with open(stderr, 'w') as err_file:
        process = subprocess.Popen([str(script), 'ladder', '--output', str(output)],
                                   env=ros_subprocess_env, stdout=subprocess.DEVNULL,
                                   stderr=err_file, text=True)
    try:
        bag = output / 'ladder' / 'gpc' / 'bag'
        # The first progress line: the loop runs (and the bag records) for a simulated second.
        deadline = time.monotonic() + 60
        while 'ladder [gpc]: t = ' not in stderr.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        process.send_signal(sig)
        process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    err = stderr.read_text()
    assert process.returncode == 130, err
    assert 'pam_experiment: interrupted' in err
    assert 'Traceback' not in err and 'Exception in' not in err
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts['/joint_states'] > 10
    assert not (output / 'metrics.json').exists()


def test_logger_skips_and_counts_unreadable_messages(ros_context, spin_nodes, wait_until):
    """Bytes no reader can decode neither end the run's logging nor shift its series."""
    from rclpy.node import Node
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, Float64MultiArray

    from pam_control.experiment import _Logger
    from pam_sim.ros_common import RELIABLE_QOS, Topics

    listener = Node('experiment_logger', context=ros_context)
    talker = Node('garbage_talker', context=ros_context)
    logger = _Logger(listener, samples=2, done=Future())
    publishers = {topic: talker.create_publisher(kind, topic, RELIABLE_QOS) for topic, kind in (
        (Topics.JOINT_STATES, JointState), (Topics.VALVE_APPLIED, Float64),
        (Topics.ARX_PARAMS, Float64MultiArray), (Topics.GROUND_TRUTH, JointState))}
    spin_nodes(listener, talker)
    assert wait_until(lambda: all(p.get_subscription_count() for p in publishers.values()))
    garbage = b'\x00\x01\x00\x00\xff\xff\xff\x7f'     # little-endian CDR, a count far too large
    state = JointState(name=['pam_joint'], position=[0.25])
    state.header.stamp.sec = 7
    for message in (state, garbage, state):
        publishers[Topics.JOINT_STATES].publish(message)
    for message in (Float64(data=5.5), garbage, Float64(data=4.5)):
        publishers[Topics.VALVE_APPLIED].publish(message)
    publishers[Topics.ARX_PARAMS].publish(garbage)
    truth = JointState(name=['pam_joint'], position=[0.2504])
    truth.header.stamp.sec = 7
    for message in (garbage, truth):
        publishers[Topics.GROUND_TRUTH].publish(message)
    assert wait_until(lambda: len(logger.voltages) == 3 and len(logger._raw[Topics.ARX_PARAMS])
                      and logger.true_angles)
    assert wait_until(logger.done.done)
    logger.decode()
    assert logger.stamps == [7_000_000_000] * 2 and logger.angles == [0.25, 0.25]
    assert logger.true_angles == {7_000_000_000: 0.2504}     # by stamp, the garbage skipped
    assert logger.voltages[0] == 5.5 and math.isnan(logger.voltages[1])
    assert logger.voltages[2] == 4.5
    assert logger.parameters == []
    assert logger.unreadable == {Topics.JOINT_STATES: 1, Topics.VALVE_APPLIED: 1,
                                 Topics.ARX_PARAMS: 1, Topics.GROUND_TRUTH: 1}
