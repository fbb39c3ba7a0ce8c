"""The paper's MVC (eqs. 21–32): exact one-step tracking, and its refusal to cancel bad zeros."""

from __future__ import annotations

import numpy as np
import pytest

from pam_control.laws import make_law
from pam_control.mvc import MvcConfig, cancellation_problem
from pam_identify.arx import ArxModel
from pam_sim.arx_plant import ArxPlant, ArxPlantParams
from pam_sim.disturbances import DisturbanceSchedule
from pam_sim.parameters import ConfigError

MINIMUM_PHASE = ArxModel(a=(-1.5, 0.7), b=(0.05, 0.03))          # zero of B at -0.6
NON_MINIMUM_PHASE = ArxModel(a=(-1.5, 0.7), b=(0.02, 0.05))      # zero of B at -2.5


def close_loop(law, model: ArxModel, reference: np.ndarray, horizon: int = 10,
               schedule: DisturbanceSchedule | None = None, noise: float = 0.0):
    """Run ``law`` on the ARX plant that realises ``model``; return y, u, fallbacks."""
    plant = ArxPlant(ArxPlantParams.from_model(model, noise_std=noise), schedule=schedule)
    measurement = plant.reset()
    n = len(reference) - horizon - 1
    y, u, fallback = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
    for k in range(n):
        y[k] = measurement.position
        u[k] = law.compute(y[k], reference[k:k + horizon + 1], model)
        fallback[k] = law.diagnostics.fallback
        measurement = plant.step(u[k])
    return y, u, fallback


def random_steps(n: int, seed: int, amplitude: float = 0.05, hold: int = 25) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amplitude, amplitude, n // hold + 1), hold)[:n]


@pytest.mark.parametrize('model', [
    MINIMUM_PHASE,
    ArxModel(a=(-1.5, 0.7), b=(0.05, 0.03), delay=2),
    ArxModel(a=(-0.6,), b=(0.04, 0.02), delay=1, integrator=True),
    ArxModel(a=(-1.5, 0.7), b=(0.05, 0.03), offset=0.002),
], ids=['d0', 'd2', 'integrator', 'offset'])
def test_one_step_tracking_on_minimum_phase_plant(model: ArxModel) -> None:
    """Eq. 30: y(k + d + 1) = r(k + d + 1) with the true model (no noise, no saturation)."""
    reference = random_steps(400, seed=1)
    law = make_law('mvc')
    y, u, fallback = close_loop(law, model, reference)
    start = 10 + model.delay   # u(k) reaches y at k + d + 1; reference[i] = r(k + i)
    np.testing.assert_allclose(y[start:], reference[start:len(y)], atol=1e-9)
    assert not fallback.any()
    assert np.all((u > 0.0) & (u < 10.0))
    assert cancellation_problem(model, MvcConfig()) is None


def test_refuses_to_cancel_unstable_zero_and_stays_bounded() -> None:
    reference = random_steps(600, seed=2, hold=100)
    law = make_law('mvc')
    y, u, fallback = close_loop(law, NON_MINIMUM_PHASE, reference)
    assert fallback.all()
    assert 'zero' in law.problem
    assert np.max(np.abs(y)) < 2 * np.max(np.abs(reference))
    settled = np.abs(y[-10:] - reference[len(y) - 10:len(y)])
    assert np.all(settled < 1e-3)


def test_strict_mvc_on_non_minimum_phase_plant_rails() -> None:
    """The literal law cancels the zero at -2.5: u rings between the rails, y leaves the band."""
    reference = random_steps(600, seed=2, hold=100)
    law = make_law('mvc', mvc_strict=True)
    y, u, fallback = close_loop(law, NON_MINIMUM_PHASE, reference)
    assert not fallback.any()
    at_rails = np.mean((u == 0.0) | (u == 10.0))
    assert at_rails > 0.5
    assert law.diagnostics.saturated
    y_safe, _, _ = close_loop(make_law('mvc'), NON_MINIMUM_PHASE, reference)
    rms_strict = np.sqrt(np.mean((y - reference[:len(y)]) ** 2))
    rms_safe = np.sqrt(np.mean((y_safe - reference[:len(y)]) ** 2))
    assert rms_strict > 3 * rms_safe


def test_vanishing_b0_is_not_divided_by() -> None:
    model = ArxModel(a=(-1.5, 0.7), b=(1e-7, 0.05))
    reason = cancellation_problem(model, MvcConfig())
    assert reason is not None and 'b0' in reason
    law = make_law('mvc')
    y, u, fallback = close_loop(law, model, random_steps(300, seed=3))
    assert fallback.all() and np.all(np.isfinite(u))


def test_paper_models_have_zero_outside_unit_circle() -> None:
    """The paper's MGA model (Table 1) puts B's zero at -6.3: MVC must fall back on it."""
    mga = ArxPlantParams().to_model()
    reason = cancellation_problem(mga, MvcConfig())
    assert reason is not None
    assert abs(mga.zeros()[0]) == pytest.approx(6.33, abs=0.01)


def test_holds_centre_without_model_and_bad_config_refused() -> None:
    law = make_law('mvc')
    assert law.compute(0.1, np.zeros(5), None) == 5.0
    assert not law.diagnostics.model_ready
    with pytest.raises(ConfigError, match='zero_margin'):
        make_law('mvc', zero_margin=0.9)


def test_a_missing_reading_keeps_y_and_u_aligned() -> None:
    """y(k) and u(k) enter eq. 22's sums as pairs: a NaN reading holds the last one."""
    law = make_law('mvc')
    reference = np.full(3, 0.1)
    for y in (0.0, 0.01, float('nan'), 0.03):
        law.compute(y, reference, MINIMUM_PHASE)
    assert len(law._y_hist) == len(law._u_hist) == 4
    assert law._y_hist[1] == law._y_hist[2] == 0.01     # the held reading
