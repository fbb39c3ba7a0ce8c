"""
The paper's modified genetic algorithm (MGA, §2.2) after Yao & Sethares (1994).

Strategies on top of a binary GA: elitism, the G-bit improvement of the best chromosome,
roulette reproduction with linear fitness scaling among the ``D`` best, survival of the
``ρ`` best parents, crossover at parameter level, bit mutation, extinction after ``Le``
generations without improvement and termination after ``Lt``.
"""

from __future__ import annotations

import numpy as np

from pam_identify.encoding import Encoding
from pam_identify.ga import GaOutcome, GaSettings, Progress, Scorer, roulette
from pam_identify.objective import Objective, fitness_from_mse

__all__ = ['run_mga', 'linear_scaling', 'g_bit_neighbours', 'gene_crossover']


def linear_scaling(fitness: np.ndarray, multiple: float = 2.0) -> np.ndarray:
    """
    Goldberg's linear fitness scaling ``f' = α f + β``.

    The mean is kept, the best gets ``multiple`` (> 1) times the mean; where that would make
    the worst negative, the worst is mapped to 0 instead (Goldberg 1989, ch. 3).
    """
    fitness = np.asarray(fitness, dtype=float)
    mean, best, worst = fitness.mean(), fitness.max(), fitness.min()
    if not best > mean:
        return np.ones_like(fitness)
    if worst > (multiple * mean - best) / (multiple - 1.0):
        alpha = (multiple - 1.0) * mean / (best - mean)
        beta = mean * (best - multiple * mean) / (best - mean)
    else:
        alpha = mean / (mean - worst)
        beta = -worst * mean / (mean - worst)
    return np.maximum(alpha * fitness + beta, 0.0)


def g_bit_neighbours(chromosome: np.ndarray) -> np.ndarray:
    """Every copy of ``chromosome`` with exactly one bit flipped, shape (n_bits, n_bits)."""
    neighbours = np.tile(chromosome, (chromosome.size, 1))
    neighbours[np.arange(chromosome.size), np.arange(chromosome.size)] ^= 1
    return neighbours


def gene_crossover(first: np.ndarray, second: np.ndarray, encoding: Encoding, rate: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """
    Cross pairs at parameter level.

    Each gene of each pair crosses with probability ``rate`` at a random point inside the
    gene (a point of 0 swaps the whole gene).
    """
    swap = np.zeros(first.shape, dtype=bool)
    for part in encoding.slices:
        length = part.stop - part.start
        cross = rng.random(first.shape[0]) < rate
        cut = rng.integers(0, length, first.shape[0])
        swap[:, part] = cross[:, None] & (np.arange(length)[None, :] >= cut[:, None])
    return np.where(swap, second, first), np.where(swap, first, second)


def run_mga(objective: Objective, settings: GaSettings, delay: int | None = None,
            seed: int = 0, progress: Progress | None = None) -> GaOutcome:
    """
    Search the ARX parameters (and the delay) maximising ``F = 1/MSE`` with the MGA.

    Parameters
    ----------
    objective : Objective
        Data, structure and criterion (eq. 3 / 6).
    settings : GaSettings
        ``N, D, ρ, Lt, Le, Pc, Pm, q``, bits, encoding, caps.
    delay : int or None
        Fixed delay, or None to carry the 3-bit delay gene.
    seed : int
        Seed of the random generator.
    progress : callable, optional
        Called as ``progress(generation, best_fitness)`` after every generation.

    Notes
    -----
    One generation (the paper's steps 3–8):

    3. the population's fitness (only new chromosomes are scored; survivors keep theirs);
    4. elitism, and the G-bit improvement of the best chromosome: all its one-bit neighbours
       are scored as one batch and the best, if it improves, replaces it;
    6–8. stall counters (an improvement is a rise of the best fitness by more than the
       relative ``improvement``, 1e-6, rather than the paper's exact comparison, so that
       ever smaller gains of the G-bit steps do not postpone the end indefinitely);
       ``Lt`` generations without improvement end the search;
    7. after ``Le`` generations without improvement the next population is the best ``q``
       of this one plus random chromosomes (extinction) instead of the offspring;
    5. otherwise the ``D`` fittest are the parents, the ``ρ`` best of them (the improved elite
       first) survive, and ``N - ρ`` children come from pairs drawn by roulette on the linearly
       scaled fitness of the parents, crossed at parameter level (rate ``Pc``) and mutated
       bit by bit (rate ``Pm``).

    """
    rng = np.random.default_rng(seed)
    encoding = settings.make_encoding(objective, delay)
    score = Scorer(objective, encoding, settings.max_evaluations)
    n = settings.population_size
    population = rng.integers(0, 2, (min(n, score.remaining), encoding.n_bits),
                              dtype=np.uint8)
    mse = score(population)
    best_before = np.inf
    extinction_stall = termination_stall = 0
    for generation in range(1, settings.max_generations + 1):
        order = np.argsort(mse, kind='stable')
        population, mse = population[order], mse[order]
        if score.remaining > 0:  # step 4: G-bit improvement of the elite
            neighbours = g_bit_neighbours(population[0])[:score.remaining]
            neighbour_mse = score(neighbours)
            better = int(np.argmin(neighbour_mse))
            if neighbour_mse[better] < mse[0]:
                population[0], mse[0] = neighbours[better], neighbour_mse[better]
        best_fitness = score.record(mse)
        if progress is not None:
            progress(generation, best_fitness)
        if mse[0] < best_before * (1.0 - settings.improvement):  # step 6
            extinction_stall = termination_stall = 0
            best_before = mse[0]
        else:
            extinction_stall += 1
            termination_stall += 1
        if (termination_stall >= settings.stall_generations  # step 8
                or generation == settings.max_generations or score.remaining <= 0):
            break
        if extinction_stall >= settings.extinction_generations:  # step 7
            extinction_stall = 0
            keep = max(1, int(round(settings.extinction_keep * population.shape[0])))
            fresh = rng.integers(0, 2, (min(n - keep, score.remaining), encoding.n_bits),
                                 dtype=np.uint8)
            population = np.concatenate((population[:keep], fresh))
            mse = np.concatenate((mse[:keep], score(fresh)))
            continue
        parents = population[:settings.parents]  # step 5
        weights = linear_scaling(fitness_from_mse(mse[:settings.parents]), settings.scaling)
        count = min(n - settings.survivors, score.remaining)
        pairs = (count + 1) // 2
        chosen = roulette(weights, 2 * pairs, rng)
        first, second = gene_crossover(parents[chosen[0::2]], parents[chosen[1::2]], encoding,
                                       settings.crossover_rate, rng)
        children = np.concatenate((first, second))[:count]
        children ^= (rng.random(children.shape) < settings.mutation_rate).astype(np.uint8)
        population = np.concatenate((population[:settings.survivors], children))
        mse = np.concatenate((mse[:settings.survivors], score(children)))
    return score.outcome()
