"""
ARX structure selection: least squares over a grid of orders and delays.

What MATLAB's ``arxstruc`` / ``selstruc`` do, for the model of eq. 8 (and its integrator form):
for every ``na``, ``nb`` and extra dead time ``d`` of a grid, the least-squares estimate on the
estimation data and its loss ``V = RSS / M`` (the mean square equation error over ``M`` rows),
then the criteria that weigh the loss against the number of parameters ``p`` (Ljung, *System
Identification*, 2nd ed., 1999, §16.4):

* Akaike's final prediction error ``FPE = V (1 + p/M) / (1 - p/M)``,
* Akaike's information criterion ``AIC = ln V + 2 p / M`` (per sample, as MATLAB's ``aic``),
* Rissanen's minimum description length ``MDL = V (1 + p ln(M) / M)``,

and, with validation data, the loss of the same estimate on them (``arxstruc``'s figure): the
cross-validation that needs no penalty. Every structure of the grid is fitted on the same
regression rows (those that the largest orders and delay allow), so the losses compare.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pam_identify.arx import ArxModel
from pam_identify.least_squares import regression
from pam_identify.objective import MAX_DELAY, IdentificationError, ModelStructure, finite_signal

__all__ = ['CRITERIA', 'StructureFit', 'StructureGrid', 'scan_structures', 'best_structure']

#: Selection criteria; ``validation`` needs validation data.
CRITERIA = ('mdl', 'aic', 'fpe', 'validation')


@dataclass(frozen=True)
class StructureGrid:
    """
    The structures searched: ``na`` in 1..max_na, ``nb`` in 1..max_nb, ``d`` in 0..max_delay.

    Attributes
    ----------
    max_na, max_nb : int
        Largest orders of ``A`` and ``B`` (1..10).
    max_delay : int
        Largest extra dead time ``d`` [samples] (0..7).
    integrator : bool
        Fit ``A Δy = q^-d B u + c`` instead of ``A y = q^-d B u + c``.
    offset : bool
        Estimate the constant ``c`` in every structure.

    """

    max_na: int = 4
    max_nb: int = 4
    max_delay: int = MAX_DELAY
    integrator: bool = False
    offset: bool = False

    def __post_init__(self) -> None:
        for name, low, high in (('max_na', 1, 10), ('max_nb', 1, 10),
                                ('max_delay', 0, MAX_DELAY)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise IdentificationError(f'{name} must be an integer in {low}..{high}, '
                                          f'got {value!r}')

    @property
    def start(self) -> int:
        """Return the first regression row every structure of the grid can fill."""
        return max(self.max_na + (1 if self.integrator else 0), self.max_nb + self.max_delay)

    def structures(self, sample_time: float) -> list[tuple[ModelStructure, int]]:
        """Return every ``(structure, delay)`` of the grid, by ``na``, ``nb`` and ``d``."""
        return [(ModelStructure(na=na, nb=nb, integrator=self.integrator, offset=self.offset,
                                sample_time=sample_time), delay)
                for na in range(1, self.max_na + 1) for nb in range(1, self.max_nb + 1)
                for delay in range(self.max_delay + 1)]


@dataclass(frozen=True)
class StructureFit:
    """
    The least-squares fit of one structure and its criteria.

    Attributes
    ----------
    model : ArxModel
        The estimate (no covariance: refit the chosen structure with ``pam_identify`` for it).
    parameters : int
        ``p``, the length of ``θ``.
    samples : int
        ``M``, the regression rows of the estimation data.
    loss : float
        ``V = RSS / M`` on the estimation data [output unit², of ``Δy`` when integrating].
    fpe, aic, mdl : float
        The criteria of the module docstring (lower is better).
    validation_loss : float | None
        The mean square one-step prediction error of ``model`` on the validation data.

    """

    model: ArxModel
    parameters: int
    samples: int
    loss: float
    fpe: float
    aic: float
    mdl: float
    validation_loss: float | None = None

    def criterion(self, name: str) -> float:
        """Return the value of the criterion ``name`` (one of :data:`CRITERIA`)."""
        if name == 'validation':
            if self.validation_loss is None:
                raise IdentificationError('criterion validation needs validation data')
            return self.validation_loss
        if name not in CRITERIA:
            raise IdentificationError(f'criterion must be one of {", ".join(CRITERIA)}, '
                                      f'got {name!r}')
        return float(getattr(self, name))


def _criteria(loss: float, p: int, m: int) -> tuple[float, float, float]:
    """Return ``(FPE, AIC, MDL)`` of a loss ``V`` with ``p`` parameters over ``m`` rows."""
    ratio = p / m
    fpe = loss * (1.0 + ratio) / (1.0 - ratio)
    aic = math.log(loss) + 2.0 * ratio if loss > 0.0 else -math.inf
    mdl = loss * (1.0 + p * math.log(m) / m)
    return fpe, aic, mdl


def scan_structures(u: np.ndarray, y: np.ndarray, grid: StructureGrid, *,
                    sample_time: float = 0.01,
                    validation: tuple[np.ndarray, np.ndarray] | None = None
                    ) -> list[StructureFit]:
    """
    Fit every structure of ``grid`` by least squares (eq. 8) and compute its criteria.

    Parameters
    ----------
    u, y : numpy.ndarray
        Estimation data: input deviation [V] and output [output unit], shape (N,).
    grid : StructureGrid
        The orders, delays and model form searched.
    sample_time : float
        Of the data [s], given to the models.
    validation : (u, y), optional
        Validation data of the same sampling: each fit's ``validation_loss``.

    Returns
    -------
    list of StructureFit
        In the grid's order; structures whose regression is rank deficient are left out.

    Raises
    ------
    IdentificationError
        Non-finite data, too few samples for the largest structure, or no structure fitted.

    """
    u, y = finite_signal('u', u), finite_signal('y', y)
    if u.shape != y.shape:
        raise IdentificationError(f'u and y differ in length: {u.size} and {y.size}')
    rows = y.size - grid.start
    largest = grid.max_na + grid.max_nb + (1 if grid.offset else 0)
    if rows <= 2 * largest:
        raise IdentificationError(f'need more than {grid.start + 2 * largest} samples for the '
                                  f'grid up to na={grid.max_na}, nb={grid.max_nb}, '
                                  f'd={grid.max_delay}, got {y.size}')
    if validation is not None:
        u_val, y_val = (finite_signal('validation u', validation[0]),
                        finite_signal('validation y', validation[1]))
        if u_val.shape != y_val.shape or y_val.size <= grid.start + 2 * largest:
            raise IdentificationError(f'validation data: need more than '
                                      f'{grid.start + 2 * largest} samples of u and y alike, '
                                      f'got {u_val.size} and {y_val.size}')
    fits = []
    for structure, delay in grid.structures(sample_time):
        phi, target = regression(u, y, structure, delay, grid.start)
        theta, _, rank, _ = np.linalg.lstsq(phi, target, rcond=None)
        p = phi.shape[1]
        if rank < p:
            continue
        loss = float(np.mean((target - phi @ theta) ** 2))
        validation_loss = None
        if validation is not None:
            phi_val, target_val = regression(u_val, y_val, structure, delay, grid.start)
            validation_loss = float(np.mean((target_val - phi_val @ theta) ** 2))
        fits.append(StructureFit(structure.model(theta, delay), p, target.size, loss,
                                 *_criteria(loss, p, target.size),
                                 validation_loss=validation_loss))
    if not fits:
        raise IdentificationError('no structure of the grid could be fitted: the input does '
                                  'not excite the model (constant or too short?)')
    return fits


def best_structure(fits: list[StructureFit], criterion: str = 'mdl') -> StructureFit:
    """
    Return the fit with the lowest ``criterion``; ties go to the fewest parameters.

    ``selstruc``'s automatic choice (``'mdl'`` or ``'aic'``), or the lowest validation loss.
    """
    if not fits:
        raise IdentificationError('no structure fitted to choose from')
    return min(fits, key=lambda fit: (fit.criterion(criterion), fit.parameters))
