"""Synthetic identification data for the tests: PRBS input, known ARX model, output noise."""

from __future__ import annotations

import numpy as np

from pam_identify.arx import ArxModel

# The paper's least-squares model (§3, "LMS"), with a delay of 1 sample: b1 is almost 0.
PAPER_LMS = ArxModel(a=(-1.9115, 0.91264), b=(-0.002212, 0.05933), delay=1)
# A model whose b1 is not negligible, so its delay is well defined.
DISTINCT_B1 = ArxModel(a=(-1.6, 0.63), b=(0.05, 0.03), delay=3)


def prbs(samples: int, bit_samples: int = 5, amplitude: float = 1.0, seed: int = 0,
         register: int = 9) -> np.ndarray:
    """Make a maximum-length PRBS (x^9 + x^5 + 1) of ±``amplitude``, bits ``bit_samples`` long."""
    state = np.random.default_rng(seed).integers(1, 2 ** register)
    bits = []
    while len(bits) * bit_samples < samples:
        new = ((state >> (register - 1)) ^ (state >> 4)) & 1
        state = ((state << 1) | new) & (2 ** register - 1)
        bits.append(new)
    return amplitude * (2.0 * np.repeat(bits, bit_samples)[:samples] - 1.0)


def noisy_data(model: ArxModel, seed: int, samples: int = 2000, noise_ratio: float = 0.05
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """
    Make ``(u, y, σ)``: a PRBS input and the model's output plus white noise.

    The noise std is ``noise_ratio`` times that of the noise-free output.
    """
    u = prbs(samples, seed=seed)
    clean = model.simulate(u)
    sigma = noise_ratio * float(np.std(clean))
    noise = np.random.default_rng(1000 + seed).normal(0.0, sigma, samples)
    return u, clean + noise, sigma
