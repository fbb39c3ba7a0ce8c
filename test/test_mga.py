"""
The MGA (§2.2) on synthetic data: delay, output-error optimum, against the GA and LS.

Issue 3, "Show it": the paper's LMS model (b1 ≈ 0, delay 1) and a model whose b1 is not
negligible, 2000 PRBS samples, white output noise of 5 % of the signal's std. The optimum is
found by ``scipy.optimize.least_squares`` started from the truth on the same objective. CI runs
three seeds per model and asks for all three; the ten-seed version (``-m slow``) asks for 9.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest
from _synthetic import DISTINCT_B1, PAPER_LMS, noisy_data, prbs
from scipy import optimize

from pam_identify.arx import ArxModel
from pam_identify.encoding import Encoding
from pam_identify.ga import GaSettings
from pam_identify.identification import identify
from pam_identify.mga import g_bit_neighbours, gene_crossover, linear_scaling
from pam_identify.objective import ModelStructure, Objective

TRUTHS = {'paper_lms': PAPER_LMS, 'distinct_b1': DISTINCT_B1}


def output_error_optimum(objective: Objective, truth: ArxModel) -> tuple[np.ndarray, float]:
    """Find the local optimum of the free-run error next to the truth, at its delay."""
    theta = truth.parameter_vector(with_offset=objective.structure.offset)
    solution = optimize.least_squares(lambda x: objective.residuals(x, truth.delay), theta,
                                      x_scale='jac')
    return solution.x, float(objective.mse(solution.x[None, :], truth.delay)[0])


@functools.lru_cache(maxsize=None)
def trial(name: str, seed: int) -> dict:
    """One synthetic data set and what MGA, GA (same evaluations) and LS make of it."""
    truth = TRUTHS[name]
    u, y, sigma = noisy_data(truth, seed)
    _, optimum = output_error_optimum(Objective(u, y, ModelStructure()), truth)
    mga = identify('mga', u, y, seed=seed)
    budget = replace(GaSettings(), stall_generations=10 ** 6, max_evaluations=mga.evaluations)
    ga = identify('ga', u, y, seed=seed, settings=budget)
    ls = identify('ls', u, y)
    return {'truth': truth, 'sigma2': sigma ** 2, 'optimum': optimum, 'mga': mga, 'ga': ga,
            'ls': ls}


def delay_ok(name: str, found: int, truth: ArxModel) -> bool:
    if name == 'distinct_b1':
        return found == truth.delay
    return found in (truth.delay, truth.delay + 1)  # b1 ≈ 0: d and d + 1 are nearly equal


def check_mga(name: str, seeds: range, needed: int) -> None:
    passed = []
    for seed in seeds:
        t = trial(name, seed)
        mga = t['mga']
        ok = (delay_ok(name, mga.model.delay, t['truth'])
              and mga.mse <= 1.01 * t['optimum'] and mga.mse <= 1.05 * t['sigma2'])
        passed.append(ok)
        print(f'{name} seed {seed}: delay {mga.model.delay}, MSE/optimum '
              f'{mga.mse / t["optimum"]:.5f} (before refinement '
              f'{mga.refinement["mse_before"] / t["optimum"]:.5f}), MSE/σ² '
              f'{mga.mse / t["sigma2"]:.4f}, {mga.evaluations} evaluations, '
              f'{mga.generations} generations, {mga.seconds:.2f} s')
    assert sum(passed) >= needed, passed


def check_ga(name: str, seeds: range, needed: int) -> None:
    wins = []
    for seed in seeds:
        t = trial(name, seed)
        mga, ga = t['mga'], t['ga']
        assert ga.evaluations <= mga.evaluations
        wins.append(mga.fitness > ga.fitness)
        print(f'{name} seed {seed}: MGA/GA fitness {mga.fitness / ga.fitness:.5f}, before '
              f'the refinement {ga.mse / mga.refinement["mse_before"]:.5f}, GA MSE/optimum '
              f'{ga.mse / t["optimum"]:.5f}, {ga.evaluations} evaluations each')
    assert sum(wins) >= needed, wins


def check_ls(name: str, seeds: range, factor: float) -> None:
    ratios = [trial(name, seed)['ls'].mse / trial(name, seed)['optimum'] for seed in seeds]
    print(f'{name}: least-squares simulation MSE / output-error optimum: '
          + ', '.join(f'{r:.0f}' for r in ratios))
    assert min(ratios) > factor


@pytest.mark.parametrize('name', TRUTHS)
def test_mga_finds_delay_and_output_error_optimum(name: str) -> None:
    check_mga(name, range(3), 3)


@pytest.mark.parametrize('name', TRUTHS)
def test_mga_beats_simple_ga_with_the_same_evaluations(name: str) -> None:
    check_ga(name, range(3), 3)


@pytest.mark.parametrize('name', TRUTHS)
def test_least_squares_is_biased_under_output_noise(name: str) -> None:
    check_ls(name, range(3), 100 if name == 'paper_lms' else 10)


@pytest.mark.slow
@pytest.mark.parametrize('name', TRUTHS)
def test_ten_seeds(name: str) -> None:
    check_mga(name, range(10), 9)
    check_ga(name, range(10), 9)
    check_ls(name, range(10), 100 if name == 'paper_lms' else 10)


def test_literal_encoding_falls_short() -> None:
    t = trial('paper_lms', 0)
    u, y, _ = noisy_data(PAPER_LMS, 0)
    settings = replace(GaSettings(), encoding='literal', max_evaluations=t['mga'].evaluations)
    literal = identify('mga', u, y, seed=0, refine=False, settings=settings)
    ratio = literal.mse / t['optimum']
    poles = t['mga'].refinement['mse_before'] / t['optimum']
    print(f'literal encoding over [-2, 2]: MSE {ratio:.1f} times the optimum, delay '
          f'{literal.model.delay}; pole encoding {poles:.4f} before refinement')
    assert ratio > 1.5


def test_prediction_criterion_reaches_least_squares() -> None:
    u, y, _ = noisy_data(DISTINCT_B1, seed=4)
    ls = identify('ls', u, y, delay=3, criterion='prediction')
    mga = identify('mga', u, y, delay=3, criterion='prediction', seed=4)
    assert mga.criterion == 'prediction'
    # least squares is the exact optimum of the one-step error
    assert ls.mse * (1 - 1e-9) <= mga.mse <= ls.mse * (1 + 1e-6)
    np.testing.assert_allclose(mga.model.parameter_vector(), ls.model.parameter_vector(),
                               atol=1e-4)


def test_third_order_integrator_form_with_complex_poles() -> None:
    a = np.convolve([1.0, -0.9], [1.0, -1.2, 0.5])[1:]  # a real pole and r = 0.71
    truth = ArxModel(a=tuple(a), b=(0.01, 0.005, 0.002), delay=1, integrator=True,
                     offset=2e-3)
    u = prbs(2000, seed=5)
    clean = truth.simulate(u)
    # The drift makes 5 % of std(y) hide the dynamics; take 10 % of the step size instead.
    sigma = 0.1 * np.std(np.diff(clean))
    y = clean + np.random.default_rng(5).normal(0, sigma, clean.size)
    result = identify('mga', u, y, na=3, nb=3, integrator=True, seed=5)
    objective = Objective(u, y, ModelStructure(na=3, nb=3, integrator=True, offset=True))
    _, optimum = output_error_optimum(objective, truth)
    print(f'integrator ARX(3, 3): delay {result.model.delay}, MSE/optimum '
          f'{result.mse / optimum:.5f}, MSE/σ² {result.mse / sigma ** 2:.4f}')
    assert result.model.integrator and abs(result.model.delay - truth.delay) <= 1
    assert result.mse <= 1.01 * optimum and result.mse <= 1.05 * sigma ** 2
    assert result.model.offset == pytest.approx(truth.offset, rel=0.1)
    assert np.any(np.abs(result.model.poles().imag) > 0.1)


def test_history_progress_and_reproducibility() -> None:
    u, y, _ = noisy_data(DISTINCT_B1, seed=6, samples=400)
    calls: list[tuple[int, float]] = []
    first = identify('mga', u, y, seed=6, progress=lambda g, f: calls.append((g, f)))
    second = identify('mga', u, y, seed=6)
    assert first.model == second.model
    history = first.history
    assert len(calls) == first.generations == history['best_fitness'].size
    assert history['best_parameters'].shape == (first.generations, 4)
    assert history['parameter_names'] == ['a1', 'a2', 'b1', 'b2']
    assert np.all(np.diff(history['best_fitness']) >= 0)
    assert np.all(history['mean_fitness'] <= history['best_fitness'])
    # terminated by Lt = 50 generations without improvement
    best = history['best_fitness']
    assert np.sum(best == best[-1]) >= 50
    refinement = first.refinement
    assert refinement['mse_after'] <= refinement['mse_before']
    assert refinement['mse_after'] == pytest.approx(first.mse)
    assert set(refinement) >= {'mse_before', 'mse_after', 'evaluations', 'seconds'}
    assert identify('mga', u, y, seed=6, refine=False).refinement is None


def test_linear_fitness_scaling() -> None:
    fitness = np.array([1.0, 2.0, 3.0, 10.0])
    scaled = linear_scaling(fitness, 2.0)
    assert scaled.mean() == pytest.approx(fitness.mean())
    assert scaled.max() == pytest.approx(2.0 * fitness.mean())
    assert np.all(np.diff(scaled) >= 0) and np.all(scaled >= 0)
    spread = linear_scaling(np.array([0.0, 0.1, 10.0, 10.0]), 2.0)  # would go negative
    assert spread.min() == pytest.approx(0.0) and spread.mean() == pytest.approx(5.025)
    np.testing.assert_array_equal(linear_scaling(np.full(4, 3.0)), np.ones(4))


def test_g_bit_neighbours_and_gene_crossover() -> None:
    chromosome = np.array([1, 0, 1, 1, 0], dtype=np.uint8)
    neighbours = g_bit_neighbours(chromosome)
    assert neighbours.shape == (5, 5)
    assert np.all((neighbours != chromosome).sum(axis=1) == 1)
    encoding = Encoding(ModelStructure(), kind='literal', bits=12)
    rng = np.random.default_rng(0)
    first = np.zeros((200, encoding.n_bits), dtype=np.uint8)
    second = np.ones_like(first)
    child_a, child_b = gene_crossover(first, second, encoding, 0.85, rng)
    np.testing.assert_array_equal(child_a ^ child_b, np.ones_like(first))  # bits only swap
    for part in encoding.slices:  # within a gene: a suffix from the other parent
        gene = child_a[:, part].astype(int)
        assert np.all(np.diff(gene, axis=1) >= 0)
    crossed = np.mean([child_a[:, part].any(axis=1).mean() for part in encoding.slices])
    assert 0.75 < crossed < 0.95  # rate Pc per gene
