"""MRLS estimator: convergence, re-convergence, forgetting modes and every guard case."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from pam_control.mrls import MAX_ABS_SAMPLE, MrlsConfig, MrlsEstimator
from pam_identify.arx import ArxModel

TRUE_A = (-1.5, 0.7)
TRUE_B = (0.5, 0.3)


def prbs(n: int, rng: np.random.Generator, amplitude: float = 1.0, bit: int = 1) -> np.ndarray:
    """Return a random binary sequence of ±amplitude with bits of ``bit`` samples."""
    bits = rng.choice([-amplitude, amplitude], size=n // bit + 1)
    return np.repeat(bits, bit)[:n]


def simulate(a_of_k, b_of_k, u: np.ndarray, noise: float, rng: np.random.Generator,
             delay: int = 0, offset: float = 0.0, integrator: bool = False) -> np.ndarray:
    """Simulate the ARX equation (eq. 8) with equation noise; ``u`` is the deviation [V]."""
    n = len(u)
    y = np.zeros(n)
    z = np.zeros(n)  # the regressed signal: y, or Δy with an integrator
    for k in range(n):
        a, b = a_of_k(k), b_of_k(k)
        value = offset + noise * rng.standard_normal()
        for i, ai in enumerate(a):
            if k - 1 - i >= 0:
                value -= ai * z[k - 1 - i]
        for i, bi in enumerate(b):
            if k - 1 - delay - i >= 0:
                value += bi * u[k - 1 - delay - i]
        z[k] = value
        y[k] = value + (y[k - 1] if integrator and k else 0.0)
    return y


def feed(estimator: MrlsEstimator, u: np.ndarray, y: np.ndarray, record: bool = False):
    """Feed samples; u[k] is held over [k, k+1), so y[k] is paired with u[k-1]."""
    history = []
    for k in range(1, len(y)):
        estimator.update(float(y[k]), float(u[k - 1]) + 5.0)
        if record:
            history.append(estimator.theta)
    return np.array(history)


def start_model(**kwargs) -> ArxModel:
    values = dict(a=(0.0, 0.0), b=(0.1, 0.1))
    values.update(kwargs)
    return ArxModel(**values)


@pytest.mark.parametrize('forgetting', ['adaptive', 'fixed', 'none'])
def test_converges_to_true_coefficients(forgetting: str) -> None:
    rng = np.random.default_rng(1)
    u = prbs(3000, rng)
    y = simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)
    estimator = MrlsEstimator(start_model(), MrlsConfig(
        forgetting=forgetting, forgetting_factor=0.995, dead_zone=0.0))
    feed(estimator, u, y)
    np.testing.assert_allclose(estimator.theta, TRUE_A + TRUE_B, atol=0.01)
    assert estimator.diagnostics.updates > 2900
    assert estimator.model.a == pytest.approx(TRUE_A, abs=0.01)


def test_fixed_forgetting_keeps_tracking_over_long_runs() -> None:
    """
    λ = 0.98 over 15 000 updates, b changing at 10 000: as a textbook RLS, re-converged.

    A trace carried from step to step instead of taken from C drifted by 1/λ a step (1e6
    against a true 0.08 after 5000 steps), and the cap then shrank the real C: b ended at
    (0.61, 0.22) of (0.8, 0.1).
    """
    rng = np.random.default_rng(8)
    u = prbs(15_000, rng, amplitude=0.2, bit=5)
    y = simulate(lambda k: (-1.5, 0.7), lambda k: (0.5, 0.3) if k < 10_000 else (0.8, 0.1), u,
                 2e-3, rng)
    estimator = MrlsEstimator(start_model(), MrlsConfig(
        forgetting='fixed', forgetting_factor=0.98, dead_zone=0.0))
    feed(estimator, u, y)
    np.testing.assert_allclose(estimator.theta, [-1.5, 0.7, 0.8, 0.1], atol=0.01)
    assert estimator.diagnostics.resets == 0
    assert estimator.diagnostics.covariance_trace < 100.0   # bounded, nowhere near the cap


def test_a_fixed_offset_is_part_of_the_prediction() -> None:
    """Not estimated, the model's c still enters ê: started at the truth, it stays there."""
    rng = np.random.default_rng(3)
    truth = ArxModel(a=(-0.9,), b=(0.02, 0.01), integrator=True, offset=2e-3)
    u = prbs(3000, rng, amplitude=0.2, bit=5)
    y = truth.simulate(u)
    estimator = MrlsEstimator(truth, MrlsConfig(dead_zone=0.0, max_abs_output=1e6))
    feed(estimator, u, y)
    assert abs(estimator.diagnostics.prediction_error) < 1e-9
    np.testing.assert_allclose(estimator.theta, [-0.9, 0.02, 0.01], atol=1e-6)
    assert estimator.model.offset == 2e-3


def test_adaptive_forgetting_reconverges_faster_than_none() -> None:
    rng = np.random.default_rng(2)
    change = 1500
    new_b = (0.9, 0.1)
    u = prbs(2500, rng)
    y = simulate(lambda k: TRUE_A, lambda k: TRUE_B if k < change else new_b, u, 0.01, rng)
    truth_after = np.array(TRUE_A + new_b)
    errors = {}
    for forgetting in ('adaptive', 'none'):
        estimator = MrlsEstimator(start_model(), MrlsConfig(forgetting=forgetting,
                                                            dead_zone=0.0))
        history = feed(estimator, u, y, record=True)
        # samples after the change until every coefficient is within 0.02 of the new truth
        err = np.max(np.abs(history[change:] - truth_after), axis=1)
        within = np.flatnonzero(err > 0.02)
        errors[forgetting] = (within[-1] + 1) if within.size else 0
        assert np.all(np.isfinite(history))
    assert errors['adaptive'] < 30, errors      # the listing's order: 7 samples (was 73)
    assert errors['none'] > 3 * errors['adaptive'], errors


def listing_3_3(u, y, theta, covariance, rho, phi, lambda_, nu):
    """Bobál et al. (2005) listing 3.3's recursion for a 2nd-order ARX model, step by step."""
    steps = []
    for k in range(2, len(y)):
        d = np.array([-y[k - 1], -y[k - 2], u[k - 1], u[k - 2]])
        error = y[k] - theta @ d
        xi = d @ covariance @ d
        theta = theta + covariance @ d / (1 + xi) * error
        epsilon = phi - (1 - phi) / xi
        covariance = covariance - np.outer(covariance @ d, d @ covariance) / (1 / epsilon + xi)
        lambda_ = phi * (lambda_ + error ** 2 / (1 + xi))
        nu = phi * (nu + 1)
        eta = error ** 2 / lambda_
        phi = 1 / (1 + (1 + rho) * (math.log(1 + xi) + ((nu + 1) * eta / (1 + xi + eta) - 1)
                                    * xi / (1 + xi)))
        steps.append((theta, phi))
    return steps


def test_adaptive_forgetting_follows_the_listing_step_by_step() -> None:
    """Eqs. 13–20 in the book's order: φ of step k comes from step k−1, η uses λ_k."""
    rng = np.random.default_rng(4)
    u = prbs(200, rng)
    y = simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)
    config = MrlsConfig(dead_zone=0.0, covariance_scale=1.0, initial_covariance=1e3,
                        max_prediction_error=100.0, project_gain_sign=False,
                        max_pole_radius=2.0)         # no outlier test, no projection
    estimator = MrlsEstimator(start_model(), config)
    expected = listing_3_3(u, y, np.array(start_model().a + start_model().b),
                           1e3 * np.eye(4), config.rho, config.phi0, config.lambda0, config.nu0)
    for k in (0, 1):                 # fill the regressor (the listing starts from a full d)
        assert not estimator.update(float(y[k]), float(u[k - 1]) + 5.0)
    for k in range(2, len(y)):
        estimator.update(float(y[k]), float(u[k - 1]) + 5.0)
        theta, phi = expected[k - 2]
        np.testing.assert_allclose(estimator.theta, theta, rtol=1e-9, atol=1e-12)
        assert estimator.diagnostics.forgetting == pytest.approx(phi, rel=1e-9)


@pytest.mark.parametrize('forgetting, tolerance', [('none', 2e-3), ('adaptive', 0.03)])
def test_integrator_model_with_offset_and_delay(forgetting: str, tolerance: float) -> None:
    rng = np.random.default_rng(3)
    a, b, c = (-0.6, 0.1), (0.02, 0.05), 0.001
    u = prbs(4000, rng, 0.2, bit=5)
    y = simulate(lambda k: a, lambda k: b, u, 0.0005, rng, delay=1, offset=c, integrator=True)
    estimator = MrlsEstimator(
        start_model(b=(0.01, 0.01), delay=1, integrator=True),
        MrlsConfig(forgetting=forgetting, dead_zone=0.0, estimate_offset=True,
                   initial_covariance=1e4, max_abs_output=1e3))   # y drifts over many turns
    feed(estimator, u, y)
    np.testing.assert_allclose(estimator.theta, a + b + (c,), atol=tolerance)
    assert estimator.model.offset == pytest.approx(c, abs=tolerance / 4)
    assert estimator.model.integrator and estimator.model.delay == 1


def test_initial_covariance_taken_from_model() -> None:
    covariance = np.diag([1.0, 2.0, 3.0, 4.0])
    estimator = MrlsEstimator(start_model(covariance=covariance),
                              MrlsConfig(covariance_scale=1.0))
    np.testing.assert_allclose(estimator.covariance, covariance)
    quantum = 2 * math.pi / 3600   # default: least squares' σ²(ΦᵀΦ)⁻¹ over one quantum²
    scaled = MrlsEstimator(start_model(covariance=covariance), MrlsConfig())
    np.testing.assert_allclose(scaled.covariance, covariance / quantum ** 2)
    plain = MrlsEstimator(start_model(), MrlsConfig(initial_covariance=50.0))
    np.testing.assert_allclose(plain.covariance, 50.0 * np.eye(4))
    with_offset = MrlsEstimator(start_model(covariance=covariance), MrlsConfig(
        estimate_offset=True, initial_covariance=7.0, covariance_scale=1.0))
    assert with_offset.covariance[4, 4] == 7.0
    np.testing.assert_allclose(with_offset.covariance[:4, :4], covariance)


def test_zero_regressor_skips_covariance_update() -> None:
    """ξ = 0 (eq. 16 would divide by zero): no NaN, C unchanged."""
    estimator = MrlsEstimator(start_model(), MrlsConfig(dead_zone=0.0))
    before = estimator.covariance
    for _ in range(5):
        estimator.update(0.0, 5.0)
    assert not estimator.update(1.0, 5.0)   # error 1 with a zero regressor: θ unchanged
    assert np.all(np.isfinite(estimator.theta))
    np.testing.assert_array_equal(estimator.covariance, before)
    assert math.isfinite(estimator.diagnostics.forgetting)


def constant_plant_data(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Return 600 samples of PRBS input and the constant plant's output (noise 0.01)."""
    rng = np.random.default_rng(seed)
    u = prbs(600, rng)
    return u, simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)


def test_nonfinite_samples_are_skipped_and_counted() -> None:
    u, y = constant_plant_data(4)
    y[100] = np.nan
    y[200] = np.inf
    u[300] = -np.inf
    estimator = MrlsEstimator(start_model(), MrlsConfig(dead_zone=0.0))
    feed(estimator, u, y)
    diagnostics = estimator.diagnostics
    assert diagnostics.skipped_nonfinite == 3
    assert np.all(np.isfinite(estimator.theta)) and np.all(np.isfinite(estimator.covariance))
    np.testing.assert_allclose(estimator.theta, TRUE_A + TRUE_B, atol=0.03)


def test_outliers_are_skipped_and_the_estimate_kept() -> None:
    u, y = constant_plant_data(5)
    estimator = MrlsEstimator(start_model(), MrlsConfig(dead_zone=0.0))
    feed(estimator, u[:300], y[:300])
    good, outliers = estimator.theta, estimator.diagnostics.outlier_skips
    for value in (3.0, -3.0, 5.0):      # plausible angles, predicted worse than 1 rad
        estimator.update(value, 5.0)
    np.testing.assert_array_equal(estimator.theta, good)
    assert estimator.diagnostics.outlier_skips == outliers + 3
    feed(estimator, u[300:], y[300:])
    np.testing.assert_allclose(estimator.theta, TRUE_A + TRUE_B, atol=0.02)


def test_implausible_burst_leaves_theta_and_phi_untouched() -> None:
    """
    Finite garbage is rejected before any arithmetic and never enters a regressor.

    Before the plausibility guard, 30 rad or 60 V passed (the regressor held the same garbage,
    so the prediction error was small) and φ fell to 0.035 at once.
    """
    rng = np.random.default_rng(8)
    a, b = (-1.85, 0.855), (0.0005, 0.0005)        # the slow joint of the node's default model
    u = prbs(3000, rng, amplitude=2.0, bit=20)
    y = simulate(lambda k: a, lambda k: b, u, 1e-3, rng)
    estimator = MrlsEstimator(ArxModel(a=(-1.8, 0.81), b=(0.001, 0.001)),
                              MrlsConfig(dead_zone=0.0))
    before = []
    for k in range(1, 2000):
        estimator.update(float(y[k]), float(u[k - 1]) + 5.0)
        before.append(estimator.diagnostics.forgetting)
    theta, phi = estimator.theta, estimator.diagnostics.forgetting
    burst = ([(30.0, None)] * 4 + [(None, 60.0)] * 4 + [(-7.0, -6.0)] * 2
             + [(1e300, None), (None, 1e300), (-1e300, -1e300), (1e140, None), (None, -1e140)])
    with warnings.catch_warnings(), np.errstate(all='raise'):
        warnings.simplefilter('error')
        for k, (angle, voltage) in enumerate(burst, start=2000):
            assert not estimator.update(float(y[k]) if angle is None else angle,
                                        float(u[k - 1]) + 5.0 if voltage is None else voltage)
        np.testing.assert_array_equal(estimator.theta, theta)
        assert estimator.diagnostics.forgetting == phi
        assert estimator.diagnostics.implausible_skips == len(burst)
        assert estimator.diagnostics.skipped_nonfinite == 0
        # The regressor history is rebuilt from good samples only: estimation goes on.
        updates = estimator.diagnostics.updates
        start = 2000 + len(burst) - 1
        forgetting = []
        for k in range(start + 1, len(y)):
            estimator.update(float(y[k]), float(u[k - 1]) + 5.0)
            forgetting.append(estimator.diagnostics.forgetting)
    assert estimator.diagnostics.updates > updates + 900
    assert min(forgetting) > 0.8 * min(before[-1000:])     # φ as low as without garbage
    np.testing.assert_allclose(estimator.theta, a + b, atol=0.01)


@pytest.mark.parametrize('forgetting', ['adaptive', 'fixed', 'none'])
def test_huge_values_reset_to_last_good_estimate(forgetting: str) -> None:
    """Without outlier and plausibility guards a jump beyond max_abs_parameter is undone."""
    rng = np.random.default_rng(5)
    u = prbs(400, rng)
    y = simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)
    estimator = MrlsEstimator(start_model(), MrlsConfig(
        forgetting=forgetting, dead_zone=0.0, max_prediction_error=1e300,
        max_abs_output=MAX_ABS_SAMPLE, max_abs_input=MAX_ABS_SAMPLE))
    feed(estimator, u[:300], y[:300])
    estimator.update(1e100, 5.0)
    assert estimator.diagnostics.resets == 1
    for value in (-1e100, 1e120, 1e300, -1e308, 1e100):
        estimator.update(value, 5.0)
    feed(estimator, u[300:], y[300:])
    assert np.all(np.isfinite(estimator.theta)) and np.all(np.isfinite(estimator.covariance))
    assert np.all(np.abs(estimator.theta) < 1e6)
    assert math.isfinite(estimator.diagnostics.forgetting)


def test_covariance_stays_symmetric_and_bounded_without_excitation() -> None:
    estimator = MrlsEstimator(start_model(), MrlsConfig(
        forgetting='fixed', forgetting_factor=0.9, dead_zone=0.0, max_covariance_trace=1e4))
    rng = np.random.default_rng(6)
    for k in range(2000):   # constant input: poor excitation, exponential forgetting winds up
        estimator.update(float(rng.normal(0.0, 1e-3)), 5.0 + 1e-3)
    covariance = estimator.covariance
    np.testing.assert_array_equal(covariance, covariance.T)
    assert np.trace(covariance) <= 1e4 * (1 + 1e-9)
    assert np.all(np.linalg.eigvalsh(covariance) > -1e-9)


def test_dead_zone_ignores_quantisation_noise() -> None:
    quantum = 2 * math.pi / 3600
    estimator = MrlsEstimator(start_model(integrator=True), MrlsConfig(dead_zone=2 * quantum))
    rng = np.random.default_rng(7)
    theta0 = estimator.theta
    for k in range(500):  # a hold: the encoder flickers by one quantum
        estimator.update(quantum * float(rng.integers(0, 2)), 5.0)
    np.testing.assert_array_equal(estimator.theta, theta0)
    assert estimator.diagnostics.dead_zone_skips >= 490
    assert estimator.diagnostics.updates == 0


def test_projection_keeps_gain_sign_and_stable_poles() -> None:
    rng = np.random.default_rng(8)
    u = prbs(1500, rng)
    # data from a plant with the opposite gain sign
    y = simulate(lambda k: (-0.5,), lambda k: (-0.4,), u, 0.01, rng)
    estimator = MrlsEstimator(start_model(a=(-0.5,), b=(0.4,)), MrlsConfig(dead_zone=0.0))
    feed(estimator, u, y)
    assert estimator.diagnostics.projections > 0
    assert estimator.theta[1] > 0
    # data from an unstable plant: A's root must stay inside the unit circle
    y = simulate(lambda k: (-1.05,), lambda k: (0.4,), u[:300], 0.01, rng)
    estimator = MrlsEstimator(start_model(a=(-0.5,), b=(0.4,)), MrlsConfig(dead_zone=0.0))
    feed(estimator, u[:300], y)
    assert estimator.diagnostics.projections > 0
    assert abs(estimator.theta[0]) < 1.0


def test_degree_model_uses_rad_inputs() -> None:
    """A model in degrees is fed in rad (REP-103) and estimated in degrees."""
    rng = np.random.default_rng(9)
    u = prbs(3000, rng)
    y_deg = simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)
    estimator = MrlsEstimator(start_model(output_unit='deg'), MrlsConfig(dead_zone=0.0))
    feed(estimator, u, np.radians(y_deg))
    np.testing.assert_allclose(estimator.theta, TRUE_A + TRUE_B, atol=0.01)
    assert estimator.model.output_unit == 'deg'


def test_initial_covariance_rule_uses_the_noise_variance() -> None:
    """C0 = covariance / noise_variance, else covariance·covariance_scale, else c·I."""
    covariance = np.diag([1.0, 2.0, 3.0, 4.0]) * 1e-6
    odd_scale = MrlsConfig(covariance_scale=7.0, initial_covariance=50.0)
    given = MrlsEstimator(start_model(covariance=covariance, noise_variance=2e-6), odd_scale)
    np.testing.assert_allclose(given.covariance, covariance / 2e-6)
    for variance in (None, 0.0):    # no σ² (a hand-written file), or a useless one
        fallback = MrlsEstimator(start_model(covariance=covariance, noise_variance=variance),
                                 odd_scale)
        np.testing.assert_allclose(fallback.covariance, covariance * 7.0)
    plain = MrlsEstimator(start_model(noise_variance=2e-6), odd_scale)
    np.testing.assert_allclose(plain.covariance, 50.0 * np.eye(4))
    # in degrees: both branches agree when covariance_scale is 1/σ² in rad²
    degrees = start_model(covariance=covariance, noise_variance=2e-6).in_unit('deg')
    in_deg = MrlsEstimator(degrees, odd_scale)
    np.testing.assert_allclose(in_deg.covariance, degrees.covariance / degrees.noise_variance)
    stripped = MrlsEstimator(replace(degrees, noise_variance=None),
                             MrlsConfig(covariance_scale=1 / 2e-6))
    np.testing.assert_allclose(stripped.covariance, in_deg.covariance, rtol=1e-12)


@pytest.mark.parametrize('noise_variance', [2e-6, None])
def test_model_carries_sigma2_c_so_a_new_estimator_continues_from_c(noise_variance) -> None:
    """The estimate's model holds σ²·C and σ²: rebuilt with any config, C goes on as it was."""
    rng = np.random.default_rng(11)
    u = prbs(300, rng)
    y = simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)
    covariance = None if noise_variance is None else np.eye(4) * 1e-5
    estimator = MrlsEstimator(start_model(covariance=covariance, noise_variance=noise_variance),
                              MrlsConfig(dead_zone=0.0))
    feed(estimator, u, y)
    model = estimator.model
    sigma2 = noise_variance if noise_variance is not None else (2 * math.pi / 3600) ** 2
    assert model.noise_variance == pytest.approx(sigma2)
    np.testing.assert_allclose(model.covariance, sigma2 * estimator.covariance)
    again = MrlsEstimator(model, MrlsConfig(covariance_scale=1.0, initial_covariance=3.0))
    np.testing.assert_allclose(again.covariance, estimator.covariance, rtol=1e-12)
    np.testing.assert_array_equal(again.theta, estimator.theta)


def test_reconfigured_goes_on_where_the_estimator_was() -> None:
    """A settings change that does not touch the recursion leaves the run exactly as it was."""
    u, y = constant_plant_data(5)
    original = MrlsEstimator(start_model(), MrlsConfig(dead_zone=0.0))
    feed(original, u[:300], y[:300])
    copy = original.reconfigured(replace(original.config, max_abs_parameter=1e7))
    assert copy.diagnostics == original.diagnostics
    for k in range(300, 600):      # the regressor history went over too: no sample is lost
        changed = original.update(float(y[k]), float(u[k - 1]) + 5.0)
        assert copy.update(float(y[k]), float(u[k - 1]) + 5.0) == changed
    np.testing.assert_array_equal(copy.theta, original.theta)
    np.testing.assert_array_equal(copy.covariance, original.covariance)
    assert copy.diagnostics == original.diagnostics
    # a new start value restarts its part of the forgetting state; the counters stay
    restarted = original.reconfigured(replace(original.config, phi0=0.9))
    assert restarted.diagnostics.forgetting == 0.9
    assert restarted.diagnostics.lambda_ == original.diagnostics.lambda_
    assert restarted.diagnostics.updates == original.diagnostics.updates > 500
    # estimate_offset on: θ grows by c, the estimate and the counters go on
    with_offset = original.reconfigured(replace(original.config, estimate_offset=True))
    np.testing.assert_array_equal(with_offset.theta[:4], original.theta)
    assert with_offset.theta[4] == 0.0
    assert with_offset.diagnostics.updates == original.diagnostics.updates
    # ... and a restart still goes back to the model it was started from, c added
    with_offset.restart_estimate()
    np.testing.assert_array_equal(with_offset.theta, [*start_model().parameter_vector(), 0.0])
    without = with_offset.reconfigured(replace(with_offset.config, estimate_offset=False))
    without.restart_estimate()
    np.testing.assert_array_equal(without.theta, start_model().parameter_vector())


def test_restart_estimate_returns_to_the_initial_model_and_keeps_the_counters() -> None:
    """After a plant change, a restart goes back to the start model and re-converges at once."""
    rng = np.random.default_rng(8)
    u = prbs(1200, rng)
    y = simulate(lambda k: TRUE_A, lambda k: TRUE_B, u, 0.01, rng)
    initial = start_model()
    config = MrlsConfig(dead_zone=0.0, max_prediction_error=10.0)   # the start model is far off
    estimator = MrlsEstimator(initial, config)
    feed(estimator, u[:600], y[:600])
    start_covariance = MrlsEstimator(initial, config).covariance
    updates = estimator.diagnostics.updates
    assert np.max(np.abs(estimator.theta - np.array(TRUE_A + TRUE_B))) < 0.05
    estimator.restart_estimate()
    np.testing.assert_array_equal(estimator.theta, initial.parameter_vector())
    np.testing.assert_array_equal(estimator.covariance, start_covariance)
    assert estimator.diagnostics.forgetting == estimator.config.phi0
    assert estimator.diagnostics.updates == updates           # the counters only grow
    # the regressor history is kept: the very next sample updates, from the initial model
    assert estimator.update(float(y[600]), float(u[599]) + 5.0)
    assert estimator.diagnostics.updates == updates + 1
    feed(estimator, u[600:], y[600:])
    assert np.max(np.abs(estimator.theta - np.array(TRUE_A + TRUE_B))) < 0.05
