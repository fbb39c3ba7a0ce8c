"""Small polynomial tools in ``q^-1`` for the estimator and the control laws (numpy only)."""

from __future__ import annotations

import numpy as np

__all__ = ['roots_inside', 'diophantine', 'polynomial_zeros']


def roots_inside(poly: np.ndarray | list[float], radius: float = 1.0) -> bool:
    """
    Tell whether every root of ``z^n P(z^-1)`` lies strictly inside ``|z| < radius``.

    Parameters
    ----------
    poly : array_like
        ``[p0, p1, ..., pn]``, ascending powers of ``q^-1``, ``p0 != 0``.
    radius : float
        Radius of the admissible disc (> 0).

    Notes
    -----
    Schur–Cohn–Jury step-down recursion on the polynomial scaled to the unit disc
    (``p_i radius^-i``): a reflection coefficient ``|k| >= 1`` means a root on or outside the
    circle. A handful of float operations for the orders used here, so the estimator's projection
    can run it on every accepted update (``numpy.roots`` costs ~30 µs).

    """
    coefficients = [float(v) / radius ** i for i, v in enumerate(poly)]
    if coefficients[0] == 0.0:
        return False
    while len(coefficients) > 1:
        k = coefficients[-1] / coefficients[0]
        if not abs(k) < 1.0:
            return False
        scale = 1.0 - k * k
        n = len(coefficients) - 1
        coefficients = [(coefficients[i] - k * coefficients[n - i]) / scale for i in range(n)]
    return True


def polynomial_zeros(poly: np.ndarray | list[float]) -> np.ndarray:
    """Roots of ``z^n P(z^-1)`` for ``P = [p0, ..., pn]`` (leading zeros dropped)."""
    values = np.trim_zeros(np.asarray(poly, dtype=float), 'f')
    return np.roots(values) if values.size > 1 else np.array([])


def diophantine(a: np.ndarray, steps: int, c: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """
    Solve ``C = E A + q^-steps F`` for the ``steps``-ahead predictor.

    Parameters
    ----------
    a : numpy.ndarray
        Monic ``A(q^-1)``, ascending powers.
    steps : int
        Prediction horizon ``j >= 1`` (``d + 1`` for the MVC of eqs. 21–29).
    c : numpy.ndarray, optional
        Monic ``C(q^-1)`` (default 1).

    Returns
    -------
    e, f : numpy.ndarray
        ``E`` of degree ``steps - 1`` and ``F`` of degree ``max(deg A, deg C) - 1``, ascending
        powers. For ``A y = q^-steps B' u + e`` (``C = 1``) this gives the predictor
        ``y(k + steps) = F y(k) + E B' u(k) + E e(k + steps)`` used by the MVC (eqs. 25–29).

    Notes
    -----
    Long division of ``C`` by ``A`` for ``steps`` terms: ``E`` is the quotient, ``F`` the
    remainder shifted by ``q^steps``.

    """
    a = np.asarray(a, dtype=float)
    c = np.array([1.0]) if c is None else np.asarray(c, dtype=float)
    n = max(len(a), len(c)) + steps
    remainder = np.zeros(n)
    remainder[:len(c)] = c
    e = np.zeros(steps)
    for i in range(steps):
        e[i] = remainder[i] / a[0]
        remainder[i:i + len(a)] -= e[i] * a
    f_len = max(len(a), len(c)) - 1
    f = remainder[steps:steps + f_len].copy()
    return e, f
