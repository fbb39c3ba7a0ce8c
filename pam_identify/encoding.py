"""
Binary (plain or Gray) genes and the two chromosome layouts: literal and poles.

A chromosome is a row of bits; a gene is a slice of it holding one bounded parameter
(paper §2.2, step 1, eq. 4: per-parameter bounds and bit counts), plus an optional 3-bit delay
gene. Two encodings map genes to ARX candidates:

``'literal'`` (the paper's)
    every coefficient ``a_i, b_i`` (and ``c``) is a gene over ``[-bound, bound]``.
    On the paper's model one 12-bit step in ``a1`` over ``[-2, 2]`` (9.8e-4) is as large as
    ``1 + a1 + a2`` (1.1e-3), on which the DC gain hangs, so the search cannot reach the
    output-error optimum (DESIGN.md measured 18 times its MSE); kept to show the difference.
``'poles'`` (the default)
    only the roots of ``A`` are genes, in pairs, each pair either two real poles
    ``p1, p2 ∈ [-1, 1]`` (``a1 = -(p1 + p2)``, ``a2 = p1 p2``) or a complex pair
    ``r e^{±iω}``, ``r ∈ [0, 1]``, ``ω ∈ [0, π]``, chosen by one type bit (an odd ``na`` adds
    one real pole gene); plus the delay gene. ``B`` (hence the DC gain and the zeros) and the
    offset ``c`` are not genes: for given poles and delay the model output is linear in them,
    and :meth:`Objective.mse_given_poles` solves them exactly (variable projection).
    So no range has to be guessed for the gain — a range centred on the least-squares gain
    would exclude the truth under output noise, where least squares is biased — every
    candidate is stable by construction, and the search space is that of the poles only.
    The same applies to the integrator form (its extra root at 1 is implicit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pam_identify.objective import MAX_DELAY, IdentificationError, ModelStructure

__all__ = ['ENCODINGS', 'Gene', 'Decoded', 'Encoding', 'bits_to_integers']

ENCODINGS = ('poles', 'literal')


@dataclass(frozen=True)
class Gene:
    """
    One parameter's slice of the chromosome.

    ``bits`` bits map linearly onto ``[low, high]`` (``2**bits`` levels, the resolution
    ``(high - low) / (2**bits - 1)``).
    """

    name: str
    low: float
    high: float
    bits: int


@dataclass(frozen=True)
class Decoded:
    """
    Candidates decoded from a population.

    ``theta`` holds complete parameter vectors for the literal encoding; for the pole
    encoding it is None and ``a`` (with the delay) defines the candidates, ``B`` left to solve.
    """

    a: np.ndarray
    delay: np.ndarray
    theta: np.ndarray | None


def bits_to_integers(bits: np.ndarray, gray: bool) -> np.ndarray:
    """Integers of bit rows (most significant bit first), from Gray code when ``gray``."""
    bits = np.asarray(bits, dtype=np.uint8)
    if gray:
        bits = np.bitwise_xor.accumulate(bits, axis=-1)
    weights = 2 ** np.arange(bits.shape[-1] - 1, -1, -1)
    return bits.astype(np.int64) @ weights


class Encoding:
    """
    A chromosome layout: genes, then (unless the delay is fixed) a delay gene.

    Parameters
    ----------
    structure : ModelStructure
        The ARX structure the chromosomes stand for.
    kind : {'poles', 'literal'}
        See the module docstring.
    bits : int
        Bits per parameter gene (paper: 12).
    delay_bits : int
        Bits of the delay gene (paper: 3, so ``d ∈ 0..7``).
    delay : int or None
        A fixed delay (no delay gene), or None to search it.
    gray : bool
        Gray-code the genes (neighbouring values differ in one bit).
    literal_bound : float
        Bound ``η`` of every literal gene, ``|w| <= η`` (eq. 4; paper: 2).

    """

    def __init__(self, structure: ModelStructure, kind: str = 'poles', bits: int = 12,
                 delay_bits: int = 3, delay: int | None = None, gray: bool = True,
                 literal_bound: float = 2.0) -> None:
        if kind not in ENCODINGS:
            raise IdentificationError(
                f"encoding must be one of {', '.join(ENCODINGS)}, got {kind!r}")
        self.structure = structure
        self.kind = kind
        self.gray = gray
        self.fixed_delay = delay
        self.max_delay = min(MAX_DELAY, 2 ** delay_bits - 1) if delay is None else delay
        if kind == 'literal':
            names = structure.parameter_names()
            self.genes = [Gene(name, -literal_bound, literal_bound, bits) for name in names]
        else:
            self.genes = []
            for pair in range(structure.na // 2):
                self.genes.append(Gene(f'pair{pair + 1}_type', 0.0, 1.0, 1))
                self.genes.append(Gene(f'pair{pair + 1}_p1_or_r', -1.0, 1.0, bits))
                self.genes.append(Gene(f'pair{pair + 1}_p2_or_w', -1.0, 1.0, bits))
            if structure.na % 2:
                self.genes.append(Gene('real_pole', -1.0, 1.0, bits))
        if delay is None:
            self.genes.append(Gene('delay', 0.0, 2 ** delay_bits - 1.0, delay_bits))
        self.slices: list[slice] = []
        position = 0
        for gene in self.genes:
            self.slices.append(slice(position, position + gene.bits))
            position += gene.bits
        self.n_bits = position

    def values(self, population: np.ndarray) -> np.ndarray:
        """Decode the gene values, shape (P, number of genes)."""
        columns = []
        for gene, part in zip(self.genes, self.slices):
            levels = bits_to_integers(population[:, part], self.gray and gene.bits > 1)
            columns.append(gene.low + (gene.high - gene.low) * levels / (2 ** gene.bits - 1))
        return np.column_stack(columns)

    def decode(self, population: np.ndarray) -> Decoded:
        """Candidates of a population of chromosomes (P, n_bits)."""
        values = self.values(population)
        p = values.shape[0]
        if self.fixed_delay is None:
            delay = np.minimum(np.rint(values[:, -1]).astype(int), self.max_delay)
        else:
            delay = np.full(p, self.fixed_delay)
        s = self.structure
        if self.kind == 'literal':
            theta = values[:, :s.n_theta]
            return Decoded(theta[:, :s.na], delay, theta)
        a = np.ones((p, 1))
        column = 0
        for _ in range(s.na // 2):
            complex_pair = values[:, column] > 0.5
            first, second = values[:, column + 1], values[:, column + 2]
            radius, angle = (first + 1.0) / 2.0, np.pi * (second + 1.0) / 2.0
            a1 = np.where(complex_pair, -2.0 * radius * np.cos(angle), -(first + second))
            a2 = np.where(complex_pair, radius ** 2, first * second)
            a = _multiply(a, np.column_stack((np.ones(p), a1, a2)))
            column += 3
        if s.na % 2:
            a = _multiply(a, np.column_stack((np.ones(p), -values[:, column])))
        return Decoded(a[:, 1:], delay, None)


def _multiply(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Row-wise product of polynomials in ``q^-1`` (coefficient rows, ascending powers)."""
    out = np.zeros((first.shape[0], first.shape[1] + second.shape[1] - 1))
    for j in range(second.shape[1]):
        out[:, j:j + first.shape[1]] += first * second[:, j:j + 1]
    return out
