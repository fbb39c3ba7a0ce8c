"""
Wall time and accuracy of the MGA, the simple GA and scipy's differential evolution.

The data: 20 s at 100 Hz (2000 samples) of a PRBS (50 ms bits) through the paper's LMS model
with a delay of 1 sample, white output noise of 5 % of the signal's std. Every method scores
candidates with the same objective (free-run MSE). Differential evolution runs twice, a whole
population per call (``vectorized``), the delay an integer (``integrality``): over the two
real poles with B solved (``Objective.mse_given_poles``, the MGA's search space) and over the
literal coefficients in [-2, 2] (``Objective.mse``, the paper's space). Run on one core::

    python bench/bench_identification.py [--seeds 5] [--repeats 3]

Goal (issue 3): the MGA under 1 s, with DE's accuracy in less time than DE.
"""

from __future__ import annotations

import os

for _name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'  # one core, before numpy loads

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy import optimize  # noqa: E402

from pam_identify.arx import ArxModel  # noqa: E402
from pam_identify.identification import identify  # noqa: E402
from pam_identify.objective import ModelStructure, Objective  # noqa: E402

TRUTH = ArxModel(a=(-1.9115, 0.91264), b=(-0.002212, 0.05933), delay=1)


def prbs(samples: int, bit_samples: int = 5, seed: int = 0, register: int = 9) -> np.ndarray:
    """Make a ±1 maximum-length PRBS (x^9 + x^5 + 1), each bit ``bit_samples`` long."""
    state = int(np.random.default_rng(seed).integers(1, 2 ** register))
    bits = []
    while len(bits) * bit_samples < samples:
        new = ((state >> (register - 1)) ^ (state >> 4)) & 1
        state = ((state << 1) | new) & (2 ** register - 1)
        bits.append(new)
    return 2.0 * np.repeat(bits, bit_samples)[:samples] - 1.0


def data(seed: int) -> tuple[np.ndarray, np.ndarray]:
    u = prbs(2000, seed=seed)
    clean = TRUTH.simulate(u)
    noise = np.random.default_rng(1000 + seed).normal(0.0, 0.05 * np.std(clean), u.size)
    return u, clean + noise


def optimum(objective: Objective) -> float:
    """Output-error optimum near the truth (delays d and d + 1 are nearly equivalent here)."""
    best = np.inf
    for delay in (TRUTH.delay, TRUTH.delay + 1):
        x = optimize.least_squares(lambda t: objective.residuals(t, delay),
                                   TRUTH.parameter_vector(), x_scale='jac').x
        best = min(best, float(objective.mse(x[None, :], delay)[0]))
    return best


def run_de(objective: Objective, seed: int, space: str) -> tuple[float, int, float]:
    """
    Differential evolution on the same objective: (MSE, evaluations, seconds).

    ``space='poles'``: two real poles and the delay, ``B`` solved (the MGA's search space);
    ``space='literal'``: ``a1, a2, b1, b2`` over [-2, 2] and the delay (the paper's).
    """
    def cost(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x).reshape(len(bounds), -1).T  # (S, n) from DE's (n, S) or (n,)
        delay = np.rint(x[:, -1]).astype(int)
        if space == 'literal':
            mse = objective.mse(x[:, :-1], delay)
        else:
            a = np.column_stack((-(x[:, 0] + x[:, 1]), x[:, 0] * x[:, 1]))
            mse, _ = objective.mse_given_poles(a, delay)
        return np.where(np.isfinite(mse), mse, 1e300)

    width = 4 if space == 'literal' else 2
    bounds = [(-2.0, 2.0) if space == 'literal' else (-1.0, 1.0)] * width + [(0, 7)]
    started, before = time.perf_counter(), objective.evaluations
    result = optimize.differential_evolution(
        cost, bounds, integrality=[False] * width + [True], vectorized=True,
        updating='deferred', polish=False, seed=seed, tol=1e-6, maxiter=3000)
    return float(result.fun), objective.evaluations - before, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5, help='data sets / runs per method')
    parser.add_argument('--repeats', type=int, default=3,
                        help='timed repeats per run; the fastest counts (shared machines)')
    arguments = parser.parse_args()
    seeds, repeats = range(arguments.seeds), max(1, arguments.repeats)
    rows: dict[str, list[tuple[float, int, float]]] = {
        'mga': [], 'ga': [], 'de': [], 'de_literal': []}
    runs: dict[str, list[tuple[float, int, float]]] = {key: [] for key in rows}
    for seed in seeds:
        u, y = data(seed)
        objective = Objective(u, y, ModelStructure())
        best = optimum(objective)
        for _ in range(repeats):  # interleaved, so that load changes hit every method alike
            for method in ('mga', 'ga'):
                result = identify(method, u, y, seed=seed)
                runs[method].append((result.mse / best, result.evaluations, result.seconds))
            for space, key in (('poles', 'de'), ('literal', 'de_literal')):
                runs[key].append(run_de(Objective(u, y, ModelStructure()), seed, space))
                runs[key][-1] = (runs[key][-1][0] / best, *runs[key][-1][1:])
        for key, values in runs.items():
            rows[key].append(min(values, key=lambda v: v[2]))
            values.clear()
    print(f'{len(seeds)} data sets of 2000 samples (20 s at 100 Hz), paper LMS model, d = 1, '
          f'5 % output noise; one core; fastest of {repeats} runs each')
    print(f'{"method":>10} {"median s":>9} {"max s":>7} {"evaluations":>11} {"eval/s":>8} '
          f'{"MSE/optimum median":>19} {"worst":>8}')
    medians = {}
    for method, values in rows.items():
        ratio, evaluations, seconds = (np.array(v) for v in zip(*values))
        medians[method] = (np.median(seconds), np.median(ratio))
        print(f'{method:>10} {np.median(seconds):9.3f} {seconds.max():7.3f} '
              f'{int(np.median(evaluations)):11d} {np.sum(evaluations) / np.sum(seconds):8.0f} '
              f'{np.median(ratio):19.5f} {ratio.max():8.5f}')
    for key in ('de', 'de_literal'):
        print(f'MGA time / {key} time: {medians["mga"][0] / medians[key][0]:.2f}; '
              f'MGA median MSE ratio / {key}: {medians["mga"][1] / medians[key][1]:.5f}')
    print('MGA includes its final refinement (least_squares at d-1, d, d+1); GA and DE are '
          'unrefined. de: poles and delay, B solved (the MGA space); de_literal: a1, a2, b1, '
          'b2 over [-2, 2] and the delay.')


if __name__ == '__main__':
    main()
