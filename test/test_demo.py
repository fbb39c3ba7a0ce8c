"""pam_demo end to end in its quick form: PRBS bag, identification, closed loop, report."""

from __future__ import annotations

import io
import json

import pytest

from pam_control.demo import demo, main
from pam_identify.model_file import load_model

pytestmark = pytest.mark.ros


def test_quick_demo_tells_the_whole_story(tmp_path):
    stream = io.StringIO()
    report = demo(tmp_path / 'out', quick=True, record_bags=False, stream=stream)
    out = tmp_path / 'out'
    progress = stream.getvalue()
    for step in ('1/5', '2/5', '3/5', '4/5', '5/5'):
        assert f'[pam_demo] {step}' in progress
    # the PRBS bags and both identified models
    assert (out / 'prbs' / 'identification' / 'bag' / 'metadata.yaml').exists()
    gpc_model = load_model(out / 'model_gpc.yaml')
    paper_model = load_model(out / 'model_arx22.yaml')
    assert gpc_model.integrator and gpc_model.na == 3 and gpc_model.covariance is not None
    assert not paper_model.integrator and (paper_model.na, paper_model.nb) == (2, 2)
    identification = json.loads((out / 'identification' / 'identification.json').read_text())
    assert set(identification['methods']) == {'ls', 'ga', 'mga'}
    # the structure selection of the integrator form, its choice said in the report
    structure = json.loads((out / 'structure' / 'structure.json').read_text())
    assert structure['criterion'] == 'validation' and structure['grid']['integrator']
    assert len(structure['structures']) == 4 * 4 * 8
    # closed loop with the identified model: figures and metrics for each law
    metrics = json.loads((out / 'experiments' / 'metrics.json').read_text())
    for name in ('hold_load_step', 'sine'):
        laws = metrics['scenarios'][name]['laws']
        assert set(laws) == {'gpc', 'pid'}
        assert not laws['gpc']['diverged']
        assert (out / 'experiments' / name / 'compare.png').exists()
    # GPC on the identified model beats the PID baseline on the sine (DESIGN.md: preview)
    sine = metrics['scenarios']['sine']['laws']
    assert sine['gpc']['rms_error_deg'] < sine['pid']['rms_error_deg']
    text = report.read_text()
    for heading in ('## 1. Excitation', '## 2. Identification', '## 3. Closed loop',
                    '## 4. Targets', '## 5. Figures'):
        assert heading in text
    assert '| mga |' in text and '| sine | gpc |' in text
    chosen = structure['chosen']
    assert (f'na = {chosen["na"]}, nb = {chosen["nb"]}, d = {chosen["delay"]}' in text
            and '![structure](structure/structure.png)' in text)
    for line in text.splitlines():
        if line.startswith('!['):
            assert (out / line.split('](')[1].rstrip(')')).exists(), line


def test_bad_arguments_one_line_exit_2(tmp_path, capsys):
    assert main(['--output', str(tmp_path / 'x'), '--laws', 'gpc,lqr']) == 2
    assert main(['--output', str(tmp_path / 'x'), '--scenarios', 'no_such']) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith('pam_demo: error:') for line in lines)
