"""
Per-sample cost of the MRLS update and of each control law, beside plain numpy baselines.

Run: ``python bench/bench_control.py`` (one core; prints CPU µs per sample). Goals (issue 4):
estimator update <= 20 µs, gpc <= 100 µs. The baselines are measured in the same run:
a textbook RLS (``np.outer``, ``np.linalg``-free but allocation-heavy, eqs. 11–12) and a
textbook GPC that rebuilds ``G`` and solves ``(GᵀG + λI) Δu = Gᵀ(w - f)`` with
``np.linalg.solve`` and a simulated free response at every sample.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy import signal

from pam_control.laws import make_law
from pam_control.mrls import MrlsConfig, MrlsEstimator
from pam_identify.arx import ArxModel

PAM_LIKE = ArxModel(a=(-0.986, -0.473, 0.521), b=(0.0023, 0.0013, 0.00186), delay=1,
                    integrator=True)


def data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """PRBS ±0.2 V, 50 ms bits through the PAM-like model, plus 0.02° noise [V, rad]."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.choice([-0.2, 0.2], n // 5 + 1), 5)[:n]
    y = PAM_LIKE.simulate(u) + rng.normal(0.0, math.radians(0.02), n)
    return u + 5.0, y


def per_sample(factory, n: int, repeats: int = 3) -> float:
    """
    Best of ``repeats`` runs of ``factory()(k)`` for k in 0..n-1, in µs of CPU per call.

    CPU time of this process (``time.process_time``), so other processes sharing the core do
    not inflate the figure; the wall-clock cost on an idle core is about the same.
    """
    best = math.inf
    for _ in range(repeats):
        function = factory()
        start = time.process_time()
        for k in range(n):
            function(k)
        best = min(best, (time.process_time() - start) / n)
    return best * 1e6


def textbook_rls(u: np.ndarray, y: np.ndarray):
    """Eqs. 11–12 written directly with np.outer, as a first implementation would."""
    n = PAM_LIKE.na + PAM_LIKE.nb
    state = {'theta': PAM_LIKE.parameter_vector(), 'c': np.eye(n) * 1e3}
    dy = np.diff(y, prepend=y[0])

    def step(k: int) -> None:
        if k < 6:
            return
        phi = np.concatenate((-dy[k - 3:k][::-1], u[k - 4:k - 1][::-1] - 5.0))
        c = state['c']
        gain = c @ phi / (1.0 + phi @ c @ phi)
        state['theta'] = state['theta'] + gain * (dy[k] - phi @ state['theta'])
        state['c'] = c - np.outer(gain, phi @ c)
    return step


def textbook_gpc(model: ArxModel, horizon: int = 20, weight: float = 0.03):
    """GPC rebuilt every sample: step response, G, solve, free response by simulation."""
    a_tilde = np.convolve(model.full_a_polynomial(), [1.0, -1.0])
    b_poly = model.b_polynomial()
    history = {'y': [0.0] * 8, 'du': [0.0] * 8, 'u': 5.0}

    def step(y: float, reference: np.ndarray) -> float:
        history['y'] = [y] + history['y'][:-1]
        g = signal.lfilter(b_poly, model.full_a_polynomial(), np.ones(horizon + 1))[1:]
        big_g = g[:, None]
        ys = list(history['y'][:len(a_tilde) - 1])
        dus = list(history['du'])
        free = []
        for _ in range(horizon):
            value = -float(np.dot(a_tilde[1:], ys[:len(a_tilde) - 1]))
            value += float(np.dot(b_poly[1:], ([0.0] + dus)[:len(b_poly) - 1]))
            ys = [value] + ys
            dus = [0.0] + dus
            free.append(value)
        du = np.linalg.solve(big_g.T @ big_g + weight * np.eye(1),
                             big_g.T @ (reference[1:horizon + 1] - np.array(free)))[0]
        history['du'] = [du] + history['du'][:-1]
        history['u'] = min(max(history['u'] + du, 0.0), 10.0)
        return history['u']
    return step


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--samples', type=int, default=4000)
    args = parser.parse_args()
    n = args.samples
    u, y = data(n)
    reference = np.full(21, math.radians(10.0))
    rows = []

    for label, config in (('mrls adaptive, every sample updates (dead zone 0)',
                           MrlsConfig(dead_zone=0.0)),
                          ('mrls adaptive, default dead zone (1.5 quanta)', MrlsConfig()),
                          ('mrls fixed λ = 0.99, dead zone 0',
                           MrlsConfig(forgetting='fixed', dead_zone=0.0))):
        def make_runner(config: MrlsConfig = config):
            estimator = MrlsEstimator(PAM_LIKE, config)
            return lambda k: estimator.update(float(y[k]), float(u[k - 1]) if k else 5.0)
        rows.append((label, per_sample(make_runner, n)))
    rows.append(('baseline: textbook RLS (np.outer)',
                 per_sample(lambda: textbook_rls(u, y), n)))

    def law_runner(name: str, models: list[ArxModel]):
        def factory():
            law = make_law(name)
            return lambda k: law.compute(float(y[k]), reference, models[k % len(models)])
        return factory
    for name in ('gpc', 'mvc', 'pid'):
        rows.append((f'{name}, fixed model', per_sample(law_runner(name, [PAM_LIKE]), n)))
    models = [PAM_LIKE.with_parameters(PAM_LIKE.parameter_vector() * (1 + 1e-6 * i))
              for i in range(64)]
    rows.append(('gpc, model changes every sample (adaptive worst case)',
                 per_sample(law_runner('gpc', models), n)))

    def baseline_factory():
        baseline = textbook_gpc(PAM_LIKE)
        return lambda k: baseline(float(y[k]), reference)
    rows.append(('baseline: textbook GPC rebuilt every sample (np.linalg.solve)',
                 per_sample(baseline_factory, n)))

    width = max(len(label) for label, _ in rows)
    print(f'per-sample CPU cost, {n} samples, best of 3 (µs)')
    for label, cost in rows:
        print(f'  {label:<{width}}  {cost:8.1f}')
    mrls, rls = rows[0][1], rows[3][1]
    gpc_fixed, gpc_adaptive, gpc_base = rows[4][1], rows[7][1], rows[8][1]
    print(f'ratio mrls (every sample) / textbook RLS: {mrls / rls:.2f}  (goal <= 20 µs: '
          f'{"met" if mrls <= 20 else "missed"})')
    print(f'ratio gpc fixed / textbook GPC: {gpc_fixed / gpc_base:.2f}; adaptive worst case / '
          f'textbook: {gpc_adaptive / gpc_base:.2f}  (goal <= 100 µs: '
          f'{"met" if gpc_adaptive <= 100 else "missed"})')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
