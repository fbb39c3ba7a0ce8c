"""Model file (``pam_identify --out``): round trip with covariance and noise variance, bad keys."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from pam_identify.arx import ArxModel, ModelError
from pam_identify.model_file import load_model, model_from_parameters, save_model

COVARIANCE = np.array([[4e-4, -1e-4, 0.0, 0.0, 0.0],
                       [-1e-4, 3e-4, 0.0, 0.0, 0.0],
                       [0.0, 0.0, 2e-9, 5e-10, 0.0],
                       [0.0, 0.0, 5e-10, 1e-9, 0.0],
                       [0.0, 0.0, 0.0, 0.0, 1e-12]])
MODEL = ArxModel(a=(-1.2, 0.3), b=(0.004, 0.012), delay=1, integrator=True, offset=1e-5,
                 covariance=COVARIANCE, noise_variance=2.9e-6)


def test_round_trip_keeps_covariance_and_noise_variance(tmp_path) -> None:
    path = tmp_path / 'model.yaml'
    save_model(path, MODEL, comment='written by a test')
    section = yaml.safe_load(path.read_text())['/**']['ros__parameters']['model']
    assert section['noise_variance'] == pytest.approx(2.9e-6)
    loaded = load_model(path)
    assert loaded == MODEL
    assert loaded.noise_variance == MODEL.noise_variance
    np.testing.assert_array_equal(loaded.covariance, COVARIANCE)


def test_a_file_without_noise_variance_loads_without_one(tmp_path) -> None:
    bare = ArxModel(a=(-1.5, 0.6), b=(0.1, 0.2), covariance=np.eye(4))
    path = tmp_path / 'bare.yaml'
    save_model(path, bare)
    assert 'noise_variance' not in path.read_text()
    assert load_model(path).noise_variance is None
    hand_written = {'a': [-1.5, 0.6], 'b': [0.1, 0.2], 'noise_variance': 1}
    assert model_from_parameters(hand_written).noise_variance == 1.0


def test_noise_variance_follows_the_output_unit() -> None:
    degrees = MODEL.in_unit('deg')
    assert degrees.noise_variance == pytest.approx(2.9e-6 * np.degrees(1.0) ** 2)
    assert degrees.in_unit('rad').noise_variance == pytest.approx(2.9e-6)


@pytest.mark.parametrize('value', [-1e-6, float('nan'), float('inf'), 'loud'])
def test_bad_noise_variance_is_refused(value: object) -> None:
    with pytest.raises(ModelError, match='noise_variance'):
        model_from_parameters({'a': [-0.5], 'b': [0.1], 'noise_variance': value})


@pytest.mark.parametrize('value', [1.9, 0.5, -1, float('nan'), '2', True])
def test_non_integral_or_negative_delay_is_refused_not_truncated(value: object) -> None:
    with pytest.raises(ModelError, match=r'^model\.delay must be a whole number'):
        model_from_parameters({'a': [-0.5], 'b': [0.1], 'delay': value})


@pytest.mark.parametrize('value', [2, 2.0, np.int64(2)])
def test_a_whole_delay_is_read_as_that_int(value: object) -> None:
    model = model_from_parameters({'a': [-0.5], 'b': [0.1], 'delay': value})
    assert model.delay == 2 and isinstance(model.delay, int)


@pytest.mark.parametrize('value', ['false', 'true', 0, 1, None])
def test_non_bool_integrator_is_refused(value: object) -> None:
    with pytest.raises(ModelError, match=r'^model\.integrator must be true or false'):
        model_from_parameters({'a': [-0.5], 'b': [0.1], 'integrator': value})


def test_a_quoted_false_in_a_file_is_one_clear_error(tmp_path) -> None:
    """``integrator: 'false'`` (a string, truthy) is refused, not read as an integrator model."""
    path = tmp_path / 'model.yaml'
    save_model(path, MODEL)
    path.write_text(path.read_text().replace('integrator: true', "integrator: 'false'"))
    with pytest.raises(ModelError) as refused:
        load_model(path)
    assert str(refused.value) == "model.integrator must be true or false, got 'false'"
    path.write_text(path.read_text().replace("integrator: 'false'", 'integrator: false'))
    assert load_model(path).integrator is False


@pytest.mark.parametrize('content, fragment', [
    (b'/**:\n  ros__parameters:\n    model: {a: [1, 2}\n', 'not valid YAML: line 3, column'),
    (b'\xff\xfe model', 'not a text file'),
], ids=['malformed', 'binary'])
def test_unreadable_model_file_is_one_line(tmp_path, content: bytes, fragment: str) -> None:
    path = tmp_path / 'model.yaml'
    path.write_bytes(content)
    with pytest.raises(ModelError) as caught:
        load_model(path)
    assert fragment in str(caught.value) and str(path) in str(caught.value)
    assert '\n' not in str(caught.value)


def test_save_replaces_the_file_whole_and_leaves_nothing_on_failure(tmp_path) -> None:
    """The file is written beside the target and renamed: readable by others, never half."""
    target = tmp_path / 'model.yaml'
    save_model(target, ArxModel(a=(-1.5, 0.6), b=(0.02, 0.01)))
    save_model(target, ArxModel(a=(-1.6, 0.68), b=(0.04, 0.03)), comment='second')
    assert load_model(target).a == (-1.6, 0.68)
    assert target.read_text().startswith('# second\n')
    assert target.stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ['model.yaml']      # no temporary left
    with pytest.raises(OSError):
        save_model(tmp_path / 'missing' / 'model.yaml', ArxModel(a=(-0.5,), b=(0.1,)))
    assert [p.name for p in tmp_path.iterdir()] == ['model.yaml']
    # a link is followed, the file it names keeps its mode
    target.chmod(0o640)
    link = tmp_path / 'current.yaml'
    link.symlink_to(target)
    save_model(link, ArxModel(a=(-0.5,), b=(0.1,)))
    assert link.is_symlink() and load_model(target).a == (-0.5,)
    assert target.stat().st_mode & 0o777 == 0o640
