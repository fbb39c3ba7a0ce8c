"""Least-squares (equation-error) ARX fit with its covariance and an automatic delay search."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pam_identify.arx import ArxModel
from pam_identify.objective import MAX_DELAY, IdentificationError, ModelStructure

__all__ = ['LeastSquaresFit', 'regression', 'fit_least_squares', 'fit_least_squares_auto_delay',
           'equation_error_fit']


@dataclass(frozen=True)
class LeastSquaresFit:
    """
    One least-squares fit.

    Attributes
    ----------
    model : ArxModel
        The estimate, with ``covariance`` set to ``σ² (ΦᵀΦ)⁻¹`` over ``[a..., b..., (c)]`` and
        ``noise_variance`` to ``σ²`` (``residual_variance``).
    residual_variance : float
        ``σ² = RSS / (M - p)`` of the equation error [output unit², of ``Δy`` when integrating].
    residual_sum : float
        ``RSS`` over the regression window.
    samples : int
        ``M``, rows of the regression.

    """

    model: ArxModel
    residual_variance: float
    residual_sum: float
    samples: int


def regression(u: np.ndarray, y: np.ndarray, structure: ModelStructure, delay: int,
               start: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Regressor matrix ``Φ`` and target of eq. 8 for ``k = start .. N-1``.

    Rows are ``[-w(k-1) .. -w(k-na), u(k-d-1) .. u(k-d-nb), (1)]`` with target ``w(k)``, where
    ``w = y``, or ``w = Δy = y(k) - y(k-1)`` for the integrator form.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.diff(y, prepend=np.nan) if structure.integrator else y
    k = np.arange(start, y.size)
    columns = [-w[k - i] for i in range(1, structure.na + 1)]
    columns += [u[k - delay - i] for i in range(1, structure.nb + 1)]
    if structure.offset:
        columns.append(np.ones(k.size))
    return np.column_stack(columns), w[k]


def _window_start(structure: ModelStructure, max_delay: int) -> int:
    return max(structure.order, structure.nb + max_delay)


def fit_least_squares(u: np.ndarray, y: np.ndarray, structure: ModelStructure, delay: int,
                      max_delay: int = MAX_DELAY) -> LeastSquaresFit:
    """
    Minimise the equation error ``Σ (w(k) - φ(k)ᵀθ)²`` (eq. 8) for a known delay.

    Parameters
    ----------
    u, y : numpy.ndarray
        Input deviation [V] and output [output unit], shape (N,).
    structure : ModelStructure
        Orders, integrator form and offset term.
    delay : int
        Extra dead time ``d`` [samples].
    max_delay : int
        Fixes the regression window ``k >= max(order, nb + max_delay)``, so that fits with
        different delays use the same rows and their residuals compare.

    Returns
    -------
    LeastSquaresFit
        The model with covariance ``σ² (ΦᵀΦ)⁻¹`` and noise variance ``σ² = RSS / (M - p)``.

    Notes
    -----
    Under white *output* noise the regressors ``y(k-i)`` are correlated with the equation
    error, so this estimate is biased (consistent only for equation noise); the output-error
    methods (GA, MGA) exist for that case.

    """
    if not 0 <= delay <= max_delay:
        raise IdentificationError(f'delay must lie in 0..{max_delay}, got {delay}')
    phi, target = _window_regression(u, y, structure, delay, max_delay)
    p = phi.shape[1]
    theta, _, rank, _ = np.linalg.lstsq(phi, target, rcond=None)
    if rank < p:
        raise IdentificationError(
            f'the regression is rank deficient (rank {rank} < {p}): the input does not excite '
            'the model (constant or too short?)')
    return _fit_of(phi, target, structure, theta, delay)


def _window_regression(u: np.ndarray, y: np.ndarray, structure: ModelStructure, delay: int,
                       max_delay: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`regression` over the window shared by every delay, with more rows than θ."""
    start = _window_start(structure, max_delay)
    phi, target = regression(u, y, structure, delay, start)
    rows, p = phi.shape
    if rows <= p:
        raise IdentificationError(f'need more than {p + start} samples for least squares, '
                                  f'got {np.size(y)}')
    return phi, target


def _fit_of(phi: np.ndarray, target: np.ndarray, structure: ModelStructure, theta: np.ndarray,
            delay: int) -> LeastSquaresFit:
    rows, p = phi.shape
    rss = float(np.sum((target - phi @ theta) ** 2))
    sigma2 = rss / (rows - p)
    covariance = sigma2 * np.linalg.inv(phi.T @ phi)
    model = replace(structure.model(theta, delay), covariance=covariance,
                    noise_variance=sigma2)
    return LeastSquaresFit(model=model, residual_variance=sigma2, residual_sum=rss,
                           samples=rows)


def equation_error_fit(u: np.ndarray, y: np.ndarray, structure: ModelStructure,
                       theta: np.ndarray, delay: int,
                       max_delay: int = MAX_DELAY) -> LeastSquaresFit:
    """
    Return the statistics least squares gives its own estimate, for a given ``θ`` (a GA's).

    Over the regression window of :func:`fit_least_squares`: ``σ² = RSS / (M - p)`` of
    ``θ``'s one-step (equation) error and the covariance ``σ² (ΦᵀΦ)⁻¹``. ``(ΦᵀΦ)⁻¹`` depends on
    the data alone, so a model found by a search carries the same start covariance for the
    MRLS estimator (eqs. 13–20) as a least-squares one, scaled by its own ``σ²`` — without it
    the estimator would start from ``C0 = initial_covariance·I`` and its first samples would
    throw the model about.
    """
    phi, target = _window_regression(u, y, structure, delay, max_delay)
    return _fit_of(phi, target, structure, np.asarray(theta, dtype=float), delay)


def fit_least_squares_auto_delay(u: np.ndarray, y: np.ndarray, structure: ModelStructure,
                                 max_delay: int = MAX_DELAY) -> LeastSquaresFit:
    """:func:`fit_least_squares` for every ``d`` in ``0..max_delay``; the least RSS wins."""
    fits = [fit_least_squares(u, y, structure, d, max_delay) for d in range(max_delay + 1)]
    return min(fits, key=lambda fit: fit.residual_sum)
