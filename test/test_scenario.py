"""Scenario files: the shipped ones load and say what they claim; bad files are refused."""

from __future__ import annotations

import math

import pytest
import yaml

from pam_control.scenario import (ScenarioError, find_scenario, load_scenario,
                                  scenario_names)

PAPER_RUNS = {'ladder', 'sine', 'sine_disturbance_11s', 'sine_disturbances_5s_11s',
              'sine_high_load_disturbance_11s', 'ladder_lambda_097', 'ladder_lambda_099',
              'hold_load_step', 'payload_change', 'prbs_identification'}


def test_every_shipped_scenario_loads():
    names = scenario_names()
    assert PAPER_RUNS <= set(names)
    for name in names:
        scenario = find_scenario(name)
        assert scenario.name == name and scenario.duration > 0
        assert scenario.description
        scenario.schedule  # builds


def test_shipped_scenarios_say_what_the_paper_did():
    ladder = find_scenario('ladder')
    assert ladder.trajectory.ladder_step_times == (5.0, 10.0, 15.0)
    assert math.degrees(ladder.trajectory.ladder_step_height) == pytest.approx(10.0, abs=1e-4)
    assert [t for t, _ in find_scenario('sine_disturbance_11s').disturbance_events()
            if 'on' in _] == [11.0]
    assert [t for t, label in find_scenario('sine_disturbances_5s_11s').disturbance_events()
            if label.endswith('on')] == [5.0, 11.0]
    high = find_scenario('sine_high_load_disturbance_11s')
    assert high.schedule.permanent_load > 1.0 and high.schedule.load_torque(11.5) > 2.0
    for name, factor in (('ladder_lambda_097', 0.97), ('ladder_lambda_099', 0.99)):
        estimator = find_scenario(name).estimator
        assert estimator == {'forgetting': 'fixed', 'forgetting_factor': factor}
    hold = find_scenario('hold_load_step').schedule
    assert hold.load_torque(4.99) == 0.0 and hold.load_torque(9.0) == pytest.approx(1.2)
    payload = find_scenario('payload_change')
    change = payload.schedule.changes[0]
    assert (change.time, change.name) == (10.0, 'inertia')
    assert change.value == pytest.approx(2 * payload.plant['inertia'])
    prbs = find_scenario('prbs_identification')
    assert prbs.open_loop and prbs.law == '' and prbs.duration == 40.0
    assert (prbs.trajectory.prbs_amplitude, prbs.trajectory.prbs_bit_time) == (0.2, 0.06)


def _write(tmp_path, body, name='custom'):
    path = tmp_path / f'{name}.yaml'
    path.write_text(body if isinstance(body, str) else yaml.safe_dump(body))
    return path


def _good(**changes):
    scenario = {'name': 'custom', 'duration': 3.0, 'seed': 2, 'law': 'pid',
                'trajectory': {'mode': 'step', 'step_time': 0.5}}
    scenario.update(changes)
    return {'scenario': scenario}


def test_custom_file_by_path(tmp_path):
    path = _write(tmp_path, _good(disturbance={'load_times': [1.0], 'load_torques': [0.5]},
                                  plant={'inertia': 0.05}, controller={'adaptive': False}))
    scenario = find_scenario(str(path))
    assert scenario.law == 'pid' and scenario.seed == 2 and scenario.plant == {'inertia': 0.05}
    assert scenario.controller == {'adaptive': False}
    assert scenario.disturbance_events() == [(1.0, 'load +0.50 N·m on')]


@pytest.mark.parametrize('body, message', [
    ('scenario: [unclosed', 'not valid YAML'),
    ('- just a list', 'scenario:'),
    (_good(colour='red'), 'unknown key'),
    (_good(name='other'), 'does not match the file name'),
    (_good(duration=-1.0), 'duration'),
    (_good(seed=1.5), 'seed'),
    (_good(law='lqr'), 'law must be one of'),
    (_good(trajectory={'mode': 'spiral'}), 'mode must be one of'),
    (_good(trajectory={'mode': 'sine', 'sine_frequency': 'fast'}), 'trajectory'),
    (_good(trajectory={'position_min': 1.0, 'position_max': 0.0}), 'position_min'),
    (_good(trajectory={'wiggle': 1}), 'unknown field'),
    (_good(disturbance={'load_times': [1.0, 2.0], 'load_torques': [1.0]}), 'load_torques'),
    (_good(disturbance={'load_times': [-1.0], 'load_torques': [1.0]}), 'load time'),
    (_good(disturbance={'when': [1.0]}), 'unknown key'),
    (_good(plant={'mass_of_moon': 1.0}), 'unknown field'),
    (_good(plant={'encoder_pulses': 3600.5}), 'encoder_pulses must be like'),
    (_good(plant={'inertia': -0.03}), 'inertia'),
    (_good(metrics={'settling_band': 2.0}), 'settling_band'),
    (_good(estimator=[1, 2]), 'estimator must be a mapping'),
])
def test_bad_files_are_refused(tmp_path, body, message):
    path = _write(tmp_path, body)
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)


@pytest.mark.parametrize('body, message', [
    ('scenario:\n  name: custom\n  duration: [1.0\n  seed: {\n',
     "not valid YAML: line 4, column 7: expected ',' or ']', but got ':' (while parsing a "
     'flow sequence from line 3, column 13)'),
    ('scenario:\n  name: "custom\n', 'not valid YAML: line 3, column 1: found unexpected end '
     'of stream (while scanning a quoted scalar from line 2, column 9)'),
    ('scenario: 1\n extra: 2\n', 'not valid YAML: line 2, column 7: mapping values are not '
     'allowed here'),
    (b'\xff\xfe scenario', 'not a text file (byte 0 is not UTF-8)'),
])
def test_malformed_file_is_one_line_naming_the_file_and_place(tmp_path, body, message):
    # PyYAML's own text took 4-8 lines; a file not in UTF-8 raised UnicodeDecodeError.
    path = tmp_path / 'custom.yaml'
    path.write_bytes(body if isinstance(body, bytes) else body.encode())
    with pytest.raises(ScenarioError) as raised:
        load_scenario(path)
    assert str(raised.value) == f'scenario {path}: {message}'


def test_missing_scenario_names_the_known_ones(tmp_path):
    with pytest.raises(ScenarioError, match='known: .*ladder'):
        find_scenario('no_such_run')
    with pytest.raises(ScenarioError, match='cannot read'):
        find_scenario(str(tmp_path / 'absent.yaml'))
