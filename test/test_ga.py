"""Genes, encodings, the population objective and the simple GA (the paper's baseline)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _synthetic import DISTINCT_B1, noisy_data

from pam_identify.arx import ArxModel
from pam_identify.encoding import Encoding, bits_to_integers
from pam_identify.ga import GaSettings, run_simple_ga
from pam_identify.identification import identify
from pam_identify.objective import ModelStructure, Objective, fitness_from_mse
from pam_sim.parameters import ConfigError


def gray(n: int) -> int:
    return n ^ (n >> 1)


def as_bits(value: int, length: int) -> list[int]:
    return [(value >> (length - 1 - i)) & 1 for i in range(length)]


def test_binary_and_gray_genes_decode() -> None:
    values = np.arange(2 ** 6)
    plain = np.array([as_bits(v, 6) for v in values])
    coded = np.array([as_bits(gray(v), 6) for v in values])
    np.testing.assert_array_equal(bits_to_integers(plain, gray=False), values)
    np.testing.assert_array_equal(bits_to_integers(coded, gray=True), values)
    # Gray code: neighbouring values differ in exactly one bit.
    assert np.all(np.abs(np.diff(coded, axis=0)).sum(axis=1) == 1)


def test_literal_encoding_spans_its_bounds() -> None:
    encoding = Encoding(ModelStructure(), kind='literal', bits=12, literal_bound=2.0)
    assert [g.name for g in encoding.genes] == ['a1', 'a2', 'b1', 'b2', 'delay']
    assert encoding.n_bits == 4 * 12 + 3
    zeros = np.zeros((1, encoding.n_bits), dtype=np.uint8)
    top = np.array([as_bits(gray(4095), 12) * 4 + as_bits(gray(7), 3)], dtype=np.uint8)
    low, high = encoding.decode(zeros), encoding.decode(top)
    np.testing.assert_allclose(low.theta, [[-2.0] * 4])
    np.testing.assert_allclose(high.theta, [[2.0] * 4])
    assert low.delay[0] == 0 and high.delay[0] == 7
    # the paper's resolution: 4 / 4095 per step
    step = np.array([as_bits(gray(1), 12) + [0] * 39], dtype=np.uint8)
    assert encoding.decode(step).theta[0, 0] == pytest.approx(-2.0 + 4.0 / 4095)


@pytest.mark.parametrize('na', [1, 2, 3, 4])
def test_pole_encoding_is_stable_and_reaches_complex_poles(na: int) -> None:
    encoding = Encoding(ModelStructure(na=na, nb=2), kind='poles', delay=2)
    population = np.random.default_rng(na).integers(0, 2, (400, encoding.n_bits),
                                                    dtype=np.uint8)
    decoded = encoding.decode(population)
    assert decoded.theta is None and np.all(decoded.delay == 2)
    roots = [np.roots(np.r_[1.0, row]) for row in decoded.a]
    assert max(np.max(np.abs(r)) for r in roots) <= 1.0 + 1e-9
    has_complex = any(np.any(np.abs(r.imag) > 1e-6) for r in roots)
    assert has_complex == (na >= 2)


def test_objective_scores_a_population_like_single_models() -> None:
    u, y, _ = noisy_data(DISTINCT_B1, seed=0, samples=600)
    objective = Objective(u, y, ModelStructure())
    rng = np.random.default_rng(0)
    theta = DISTINCT_B1.parameter_vector() + rng.normal(0, 0.01, (5, 4))
    theta[3] = [-2.5, 1.6, 0.1, 0.1]  # unstable
    mse = objective.mse(theta, np.array([3, 3, 2, 3, 4]))
    assert mse[3] == np.inf and fitness_from_mse(mse)[3] == 0.0
    for i in (0, 1, 2, 4):
        delay = [3, 3, 2, 3, 4][i]
        model = ArxModel(a=tuple(theta[i, :2]), b=tuple(theta[i, 2:]), delay=delay)
        start = objective.start
        simulated = model.simulate(u, y_initial=objective.initial_outputs(theta[i], delay))
        assert mse[i] == pytest.approx(np.mean((simulated[start:] - y[start:]) ** 2), rel=1e-9)
    assert objective.evaluations == 5  # initial_outputs() is not a search evaluation
    # the solved B is at least as good as any B with the same poles
    best, solved = objective.mse_given_poles(theta[[0]][:, :2], 3)
    assert best[0] <= mse[0]
    assert objective.mse(solved, 3)[0] == pytest.approx(best[0], rel=1e-9)


def test_settings_are_validated() -> None:
    assert GaSettings().population_size == 100
    with pytest.raises(ConfigError, match='survivors'):
        GaSettings(parents=10, survivors=20)
    with pytest.raises(ConfigError, match='parents'):
        GaSettings(population_size=10, parents=25, survivors=5)
    with pytest.raises(ConfigError, match='mutation_rate'):
        GaSettings(mutation_rate=1.5)
    with pytest.raises(ConfigError, match='encoding'):
        GaSettings(encoding='real')


def test_simple_ga_is_seeded_and_keeps_its_best() -> None:
    u, y, sigma = noisy_data(DISTINCT_B1, seed=1, samples=800)
    objective = Objective(u, y, ModelStructure())
    settings = replace(GaSettings(), max_generations=25)
    calls: list[tuple[int, float]] = []
    first = run_simple_ga(objective, settings, seed=3, progress=lambda g, f: calls.append((g, f)))
    second = run_simple_ga(objective, settings, seed=3)
    np.testing.assert_array_equal(first.theta, second.theta)
    assert first.generations == len(calls) == 25
    assert [g for g, _ in calls] == list(range(1, 26))
    best = first.history['best_fitness']
    assert np.all(np.diff(best) >= 0) and best[-1] > best[0]
    assert first.history['best_parameters'].shape == (25, 4)
    assert first.mse == pytest.approx(objective.mse(first.theta[None], first.delay)[0])
    assert first.mse < 3 * sigma ** 2


def test_evaluation_cap_is_exact() -> None:
    u, y, _ = noisy_data(DISTINCT_B1, seed=2, samples=500)
    settings = replace(GaSettings(), max_evaluations=1234)
    result = identify('ga', u, y, settings=settings)
    assert result.evaluations == 1234
    assert result.refinement is None
    mga = identify('mga', u, y, settings=settings, refine=False)
    assert mga.evaluations == 1234
