"""The simple binary GA (the paper's baseline), and the settings and outcome the MGA shares."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pam_identify.encoding import ENCODINGS, Encoding
from pam_identify.objective import Objective, fitness_from_mse
from pam_sim.parameters import ConfigError, spec, validate

__all__ = ['GaSettings', 'GaOutcome', 'Scorer', 'run_simple_ga']

Progress = Callable[[int, float], None]


@dataclass(frozen=True)
class GaSettings:
    """
    Settings of the simple GA and of the MGA (paper §2.2; defaults are the paper's §3).

    The random seed is the ``seed`` argument of :func:`pam_identify.identification.identify`.
    """

    population_size: int = field(default=100, metadata=spec(
        '', 'N, chromosomes in each generation', 4, 100000))
    parents: int = field(default=25, metadata=spec(
        '', 'D, best chromosomes chosen as parents for mating (MGA)', 2, 100000))
    survivors: int = field(default=25, metadata=spec(
        '', 'rho, best parents surviving unchanged into the next generation (MGA)', 1, 100000))
    stall_generations: int = field(default=50, metadata=spec(
        'generations', 'Lt, generations without improvement of the best fitness before the '
        'search stops', 1, 1000000))
    extinction_generations: int = field(default=5, metadata=spec(
        'generations', 'Le, generations without improvement before extinction (MGA)',
        1, 1000000))
    crossover_rate: float = field(default=0.85, metadata=spec(
        '', 'Pc, crossover probability (per gene in the MGA, per pair in the GA)', 0.0, 1.0))
    mutation_rate: float = field(default=0.05, metadata=spec(
        '1/bit', 'Pm, probability that a bit of a child flips', 0.0, 1.0))
    extinction_keep: float = field(default=0.15, metadata=spec(
        '', 'q, fraction of the best chromosomes kept by extinction (MGA)', 0.0, 1.0,
        exclusive_minimum=True))
    bits: int = field(default=12, metadata=spec(
        'bits', 'string length of each parameter gene', 2, 30))
    delay_bits: int = field(default=3, metadata=spec(
        'bits', 'string length of the delay gene (3 bits: d in 0..7)', 1, 3))
    encoding: str = field(default='poles', metadata=spec(
        '', "chromosome layout: 'poles' (pole genes, B solved) or 'literal' "
        '(every coefficient over [-literal_bound, literal_bound], as in the paper)',
        choices=ENCODINGS))
    gray: bool = field(default=True, metadata=spec(
        '', 'Gray-code the genes (else plain binary)'))
    literal_bound: float = field(default=2.0, metadata=spec(
        'coefficient unit', 'search range |w| <= eta of the literal encoding (eq. 4)', 0.0,
        1e6, exclusive_minimum=True))
    scaling: float = field(default=2.0, metadata=spec(
        '', 'linear fitness scaling: the best parent gets this multiple of the mean (MGA)',
        1.0, 100.0, exclusive_minimum=True))
    improvement: float = field(default=1e-6, metadata=spec(
        '', 'relative rise of the best fitness that counts as an improvement for Lt and Le',
        0.0, 1.0))
    max_generations: int = field(default=1000, metadata=spec(
        'generations', 'hard cap on generations', 1, 1000000))
    max_evaluations: int = field(default=0, metadata=spec(
        'evaluations', 'hard cap on fitness evaluations (0: none)', 0, 10 ** 9))

    def __post_init__(self) -> None:
        validate(self)
        if self.parents > self.population_size:
            raise ConfigError(f'parents must be <= population_size ({self.population_size}), '
                              f'got {self.parents}')
        if self.survivors >= self.population_size:
            raise ConfigError(f'survivors must be < population_size ({self.population_size}), '
                              f'got {self.survivors}')
        if self.survivors > self.parents:
            raise ConfigError(f'survivors must be <= parents ({self.parents}), '
                              f'got {self.survivors}')

    def make_encoding(self, objective: Objective, delay: int | None) -> Encoding:
        """Build the chromosome layout these settings describe, for ``objective``."""
        return Encoding(objective.structure, kind=self.encoding, bits=self.bits,
                        delay_bits=self.delay_bits, delay=delay, gray=self.gray,
                        literal_bound=self.literal_bound)


@dataclass
class GaOutcome:
    """
    Result of one GA or MGA run (before any refinement).

    ``history`` holds per generation ``'best_fitness'`` (best so far), ``'mean_fitness'``
    (of the generation's population), ``'best_parameters'`` (g, n_theta), ``'best_delay'``
    (g,) and ``'parameter_names'``.
    """

    theta: np.ndarray
    delay: int
    mse: float
    evaluations: int
    generations: int
    seconds: float
    history: dict


class Scorer:
    """
    Decode and score populations on an objective; keep the best so far and the history.

    A chromosome scored once is not scored again (its MSE is remembered), so
    ``evaluations`` counts distinct chromosomes: survivors, unchanged children and the
    one-bit neighbours of an elite that did not move cost nothing.
    """

    def __init__(self, objective: Objective, encoding: Encoding,
                 max_evaluations: int = 0) -> None:
        self.objective = objective
        self.encoding = encoding
        self.max_evaluations = max_evaluations
        self.evaluations = 0
        self.best_mse = np.inf
        self.best_theta = np.full(objective.structure.n_theta, np.nan)
        self.best_delay = 0
        self._best: list[float] = []
        self._mean: list[float] = []
        self._parameters: list[np.ndarray] = []
        self._delays: list[int] = []
        self._known: dict[bytes, float] = {}
        self.started = time.perf_counter()

    @property
    def remaining(self) -> int:
        """Count the evaluations left under the cap (a large number without a cap)."""
        if not self.max_evaluations:
            return 2 ** 62
        return self.max_evaluations - self.evaluations

    def __call__(self, population: np.ndarray) -> np.ndarray:
        """Return the MSE of every chromosome (P, n_bits); remember the best candidate seen."""
        keys = [row.tobytes() for row in np.packbits(population, axis=1)]
        first: dict[bytes, int] = {}
        for i, key in enumerate(keys):
            if key not in self._known and key not in first:
                first[key] = i
        if first:
            rows = np.fromiter(first.values(), dtype=int, count=len(first))
            decoded = self.encoding.decode(population[rows])
            if decoded.theta is None:
                mse, theta = self.objective.mse_given_poles(decoded.a, decoded.delay)
            else:
                theta = decoded.theta
                mse = self.objective.mse(theta, decoded.delay)
            self.evaluations += rows.size
            self._known.update(zip(first, mse.tolist()))
            best = int(np.argmin(mse))
            if mse[best] < self.best_mse:
                self.best_mse = float(mse[best])
                self.best_theta = theta[best].copy()
                self.best_delay = int(decoded.delay[best])
        return np.array([self._known[key] for key in keys])

    def record(self, population_mse: np.ndarray) -> float:
        """Append one generation to the history; returns the best fitness so far."""
        best_fitness = float(fitness_from_mse(self.best_mse))
        self._best.append(best_fitness)
        self._mean.append(float(np.mean(fitness_from_mse(population_mse))))
        self._parameters.append(self.best_theta.copy())
        self._delays.append(self.best_delay)
        return best_fitness

    def outcome(self) -> GaOutcome:
        """Return the best candidate and the history."""
        history = {
            'best_fitness': np.array(self._best),
            'mean_fitness': np.array(self._mean),
            'best_parameters': np.array(self._parameters).reshape(
                len(self._parameters), self.objective.structure.n_theta),
            'best_delay': np.array(self._delays, dtype=int),
            'parameter_names': self.objective.structure.parameter_names(),
        }
        return GaOutcome(theta=self.best_theta, delay=self.best_delay, mse=self.best_mse,
                         evaluations=self.evaluations, generations=len(self._best),
                         seconds=time.perf_counter() - self.started, history=history)


def roulette(fitness: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Draw indices with probability ``F_j / Σ F`` (uniform when every fitness is 0)."""
    total = float(np.sum(fitness))
    if not np.isfinite(total) or total <= 0:
        return rng.integers(0, fitness.size, count)
    return rng.choice(fitness.size, size=count, p=fitness / total)


def run_simple_ga(objective: Objective, settings: GaSettings, delay: int | None = None,
                  seed: int = 0, progress: Progress | None = None) -> GaOutcome:
    """
    Run the simple GA: roulette on ``F = 1/MSE``, one-point crossover, bit mutation.

    Generational replacement without elitism; the best chromosome ever scored is the result.
    Stops after ``stall_generations`` without improvement, or at a cap.

    Parameters
    ----------
    objective : Objective
        Data, structure and criterion.
    settings : GaSettings
        Population size, rates, encoding, caps (parents, survivors, extinction, scaling unused).
    delay : int or None
        Fixed delay, or None to carry a delay gene.
    seed : int
        Seed of the random generator.
    progress : callable, optional
        Called as ``progress(generation, best_fitness)`` after every generation.

    """
    rng = np.random.default_rng(seed)
    encoding = settings.make_encoding(objective, delay)
    score = Scorer(objective, encoding, settings.max_evaluations)
    size = min(settings.population_size, score.remaining)
    population = rng.integers(0, 2, (size, encoding.n_bits), dtype=np.uint8)
    mse = score(population)
    stall, best = 0, np.inf
    for generation in range(1, settings.max_generations + 1):
        best_fitness = score.record(mse)
        if progress is not None:
            progress(generation, best_fitness)
        improved = score.best_mse < best * (1.0 - settings.improvement)
        stall = 0 if improved else stall + 1
        best = score.best_mse if improved else best
        if stall >= settings.stall_generations or generation == settings.max_generations:
            break
        size = min(settings.population_size, score.remaining)
        if size <= 0:
            break
        parents = population[roulette(fitness_from_mse(mse), 2 * ((size + 1) // 2), rng)]
        first, second = parents[0::2], parents[1::2]
        cut = rng.integers(1, encoding.n_bits, first.shape[0])
        cross = (rng.random(first.shape[0]) < settings.crossover_rate)[:, None]
        swap = cross & (np.arange(encoding.n_bits)[None, :] >= cut[:, None])
        children = np.concatenate((np.where(swap, second, first), np.where(swap, first, second)))
        children = children[:size]
        children ^= (rng.random(children.shape) < settings.mutation_rate).astype(np.uint8)
        population = children
        mse = score(population)
    return score.outcome()
