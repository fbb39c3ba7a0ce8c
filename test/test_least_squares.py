"""Least squares (eq. 8): exact on clean data, delay search, integrator form, bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _synthetic import DISTINCT_B1, PAPER_LMS, noisy_data, prbs
from scipy import signal

from pam_identify.arx import ArxModel
from pam_identify.ga import GaSettings
from pam_identify.identification import IdentificationError, identify
from pam_identify.least_squares import fit_least_squares, fit_least_squares_auto_delay
from pam_identify.objective import MAX_DELAY, ModelStructure


@pytest.mark.parametrize('truth', [PAPER_LMS, DISTINCT_B1])
def test_exact_parameters_on_noise_free_data(truth: ArxModel) -> None:
    u = prbs(2000, seed=1)
    y = truth.simulate(u)
    result = identify('ls', u, y, delay=truth.delay)
    np.testing.assert_allclose(result.model.a, truth.a, atol=1e-9)
    np.testing.assert_allclose(result.model.b, truth.b, atol=1e-9)
    assert result.mse < 1e-12
    assert result.model.covariance.shape == (4, 4)
    assert np.all(np.diag(result.model.covariance) < 1e-12)


@pytest.mark.parametrize('truth', [PAPER_LMS, DISTINCT_B1])
def test_delay_is_found_automatically(truth: ArxModel) -> None:
    u = prbs(2000, seed=2)
    rng = np.random.default_rng(2)
    # Equation noise (ARX's own noise model), where least squares is consistent.
    noise = ArxModel(a=truth.a, b=(1.0,)).simulate(rng.normal(0, 1e-3, 2000))
    y = truth.simulate(u) + noise
    result = identify('ls', u, y)
    assert result.model.delay == truth.delay
    assert result.evaluations == 8
    np.testing.assert_allclose(result.model.a, truth.a, atol=0.02)
    fits = [fit_least_squares(u, y, ModelStructure(), d) for d in range(8)]
    best = fit_least_squares_auto_delay(u, y, ModelStructure())
    assert best.residual_sum == min(fit.residual_sum for fit in fits)


def test_covariance_matches_the_spread_under_equation_noise() -> None:
    truth = DISTINCT_B1
    u = prbs(2000, seed=3)
    estimates = []
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        noise = ArxModel(a=truth.a, b=(1.0,)).simulate(rng.normal(0, 0.01, 2000))
        fit = fit_least_squares(u, truth.simulate(u) + noise, ModelStructure(), truth.delay)
        estimates.append(fit.model.parameter_vector())
        assert fit.residual_variance == pytest.approx(1e-4, rel=0.15)
    spread = np.std(estimates, axis=0)
    predicted = np.sqrt(np.diag(fit.model.covariance))
    # 30 samples: the sample std is within ±40 % of the true one with high probability.
    np.testing.assert_allclose(spread, predicted, rtol=0.4)


def test_integrator_form_with_offset() -> None:
    truth = ArxModel(a=(-0.8, 0.15), b=(0.02, 0.01), delay=2, integrator=True, offset=0.001)
    u = prbs(2000, seed=4)
    y = truth.simulate(u) + 0.7  # any starting angle: the integrator form does not care
    result = identify('ls', u, y, integrator=True)
    assert result.model.integrator and result.model.delay == 2
    np.testing.assert_allclose(result.model.a, truth.a, atol=1e-8)
    np.testing.assert_allclose(result.model.b, truth.b, atol=1e-9)
    assert result.model.offset == pytest.approx(truth.offset, abs=1e-9)
    assert result.model.covariance.shape == (5, 5)
    assert result.mse < 1e-12


def test_bias_under_output_noise() -> None:
    u, y, sigma = noisy_data(PAPER_LMS, seed=0)
    result = identify('ls', u, y, delay=1)
    # Output noise makes y(k-i) correlate with the equation error: the fit is biased and its
    # free-run error far above the noise floor (the MGA tests compare with the optimum).
    assert result.mse > 20 * sigma ** 2
    assert result.criterion == 'simulation'


BAD_INPUTS = [
    (dict(u=np.zeros((10, 2)), y=np.zeros(10)), 'one-dimensional'),
    (dict(u=np.ones(500), y=np.ones(400)), 'same length'),
    (dict(u=np.r_[np.ones(250), -np.ones(250)], y=np.r_[np.nan, np.zeros(499)]),
     'non-finite value.*sample 0'),
    (dict(u=np.r_[np.ones(250), np.inf, -np.ones(249)], y=np.zeros(500)), 'u holds 1'),
    (dict(u=np.ones(500), y=np.zeros(500)), 'constant'),
    (dict(u=np.tile([1.0, -1.0], 20), y=np.zeros(40)), 'at least'),
    (dict(u=['a', 'b'], y=[1.0, 2.0]), 'array of numbers'),
]


@pytest.mark.parametrize('method', ['ls', 'mga'])
@pytest.mark.parametrize('data, message', BAD_INPUTS)
def test_bad_data_is_refused(method: str, data: dict, message: str) -> None:
    with pytest.raises(IdentificationError, match=message):
        identify(method, data['u'], data['y'])


BAD_OPTIONS = [
    (dict(method='rls'), 'method must be one of'),
    (dict(criterion='free'), 'criterion must be one of'),
    (dict(na=0), 'na must lie in'),
    (dict(nb=2.5), 'nb must be an integer'),
    (dict(delay=8), 'delay must be None or an integer in 0..7'),
    (dict(delay=-1), 'delay must be'),
    (dict(sample_time=0.0), 'sample_time'),
]


@pytest.mark.parametrize('options, message', BAD_OPTIONS)
def test_bad_options_are_refused(options: dict, message: str) -> None:
    u, y, _ = noisy_data(DISTINCT_B1, seed=0, samples=300)
    arguments = dict(method='ls')
    arguments.update(options)
    method = arguments.pop('method')
    with pytest.raises(IdentificationError, match=message):
        identify(method, u, y, **arguments)


def equation_noise(truth: ArxModel, sigma: float, samples: int, seed: int) -> np.ndarray:
    """White equation error e(k) of std ``sigma`` through 1/A (1/(AΔ) with an integrator)."""
    e = np.random.default_rng(seed).normal(0, sigma, samples)
    return signal.lfilter([1.0], truth.full_a_polynomial(), e)


def window_start(structure: ModelStructure) -> int:
    """First sample of the regression window of least squares (and of Objective)."""
    return max(structure.order, structure.nb + MAX_DELAY)


@pytest.mark.parametrize('integrator', [False, True])
def test_noise_variance_is_the_equation_error_variance(integrator: bool) -> None:
    """σ² = 1e-4 of the equation error (of Δy with an integrator) is what the model carries."""
    truth = ArxModel(a=(-0.8, 0.15), b=(0.02, 0.01), delay=1, integrator=integrator)
    u = prbs(4000, seed=5)
    y = truth.simulate(u) + equation_noise(truth, 0.01, 4000, seed=5)
    result = identify('ls', u, y, integrator=integrator, offset=False)
    assert result.model.noise_variance == pytest.approx(1e-4, rel=0.08)
    structure = ModelStructure(integrator=integrator)
    fit = fit_least_squares(u, y, structure, result.model.delay)
    assert fit.model.noise_variance == fit.residual_variance
    # the same σ² as the one-step prediction error of the model, recomputed independently
    error = (y - result.model.predict(u, y))[window_start(structure):]
    assert result.model.noise_variance == pytest.approx(
        np.sum(error ** 2) / (error.size - structure.n_theta), rel=1e-9)


def test_genetic_methods_report_their_prediction_error_variance_and_covariance() -> None:
    """GA/MGA models carry their own one-step error variance (never below LS's) and σ²(ΦᵀΦ)⁻¹."""
    truth = DISTINCT_B1
    u = prbs(2000, seed=6)
    y = truth.simulate(u) + equation_noise(truth, 0.01, 2000, seed=6)
    least_model = identify('ls', u, y, delay=truth.delay).model
    least = least_model.noise_variance
    settings = replace(GaSettings(), max_generations=8, population_size=40)
    for method in ('ga', 'mga'):
        model = identify(method, u, y, delay=truth.delay, settings=settings).model
        error = (y - model.predict(u, y))[window_start(ModelStructure()):]
        assert model.noise_variance == pytest.approx(
            np.sum(error ** 2) / (error.size - 4), rel=1e-9), method
        assert model.noise_variance >= least * (1 - 1e-9), method
        # the same (ΦᵀΦ)⁻¹ as least squares at that delay, scaled by the model's own σ²
        assert model.delay == truth.delay
        np.testing.assert_allclose(
            model.covariance, least_model.covariance * (model.noise_variance / least), rtol=1e-9)
