r"""
The one ARX model type shared by identification, online estimation and control.

Naming, fixed once for the whole project (paper eqs. 5, 7, 8):

.. math::

    A(q^{-1})\,y(k) = q^{-d} B(q^{-1})\,u(k) + c + e(k)

    A = 1 + a_1 q^{-1} + \dots + a_{n_a} q^{-n_a}, \qquad
    B = b_1 q^{-1} + \dots + b_{n_b} q^{-n_b}

so ``y(k) = -a1 y(k-1) - ... + b1 u(k-d-1) + ... + c`` (eq. 8).  ``delay`` is the paper's ``d``
(``T`` in eq. 5): the number of samples *beyond* the one-sample lag that ``b1`` already carries.
The MVC section (eqs. 17, 21) renames the same coefficients ``b0, b1, ...`` with an explicit
``q^{-d-1}``: its ``b0`` is our ``b1`` (``mvc_b[i] = b[i]``), nothing else changes.

With ``integrator=True`` the model is the integrator-constrained (CARIMA-like) form
``A(q^{-1}) Δy(k) = q^{-d} B(q^{-1}) u(k) + c`` with ``Δ = 1 - q^{-1}``.

``u`` is the deviation of the valve voltage from ``input_offset`` (5 V, the closed centre) and
``y`` the joint angle in ``output_unit`` (rad on topics and in files, REP-103).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import signal

__all__ = ['ArxModel', 'ModelError']


class ModelError(ValueError):
    """An ARX model or its data is malformed."""


@dataclass(frozen=True)
class ArxModel:
    """
    A discrete-time ARX model ``A y = q^-d B u + c`` (see module docstring for naming).

    Attributes
    ----------
    a : tuple of float
        ``a1 .. a_na`` of ``A(q^-1)`` (the leading 1 is implicit).
    b : tuple of float
        ``b1 .. b_nb`` of ``B(q^-1)``.
    delay : int
        Extra dead time ``d >= 0`` in samples.
    integrator : bool
        The model acts on ``Δy`` (output increments) instead of ``y``.
    offset : float
        Constant term ``c`` [output unit per sample].
    sample_time : float
        Sample period ``Ts`` [s].
    input_offset : float
        Operating point of the input subtracted before the model [V].
    output_unit : str
        Unit of ``y``: ``'rad'`` (default) or ``'deg'``.
    covariance : numpy.ndarray or None
        Covariance of ``[a..., b..., (offset)]`` when the estimator gives one (least squares:
        ``σ² (ΦᵀΦ)⁻¹``).
    noise_variance : float or None
        ``σ²``, the variance of the equation error ``e(k)`` (of ``Δy`` with an integrator)
        [output unit²] when the estimator gives one; ``covariance / noise_variance`` is the
        unnormalised ``(ΦᵀΦ)⁻¹`` that seeds the recursive estimator (eqs. 13–15).

    """

    a: tuple[float, ...]
    b: tuple[float, ...]
    delay: int = 0
    integrator: bool = False
    offset: float = 0.0
    sample_time: float = 0.01
    input_offset: float = 5.0
    output_unit: str = 'rad'
    covariance: np.ndarray | None = field(default=None, compare=False, repr=False)
    noise_variance: float | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'a', tuple(float(v) for v in self.a))
        object.__setattr__(self, 'b', tuple(float(v) for v in self.b))
        if len(self.b) < 1:
            raise ModelError('ARX model needs at least one b coefficient')
        if int(self.delay) != self.delay or self.delay < 0:
            raise ModelError(f'delay must be an integer >= 0, got {self.delay!r}')
        object.__setattr__(self, 'delay', int(self.delay))
        if not self.sample_time > 0:
            raise ModelError(f'sample_time must be > 0 s, got {self.sample_time!r}')
        values = np.array(self.a + self.b + (self.offset,))
        if not np.all(np.isfinite(values)):
            raise ModelError(f'ARX coefficients must be finite, got a={self.a}, b={self.b}')
        if self.output_unit not in ('rad', 'deg'):
            raise ModelError(f"output_unit must be 'rad' or 'deg', got {self.output_unit!r}")
        if self.noise_variance is not None:
            try:
                variance = float(self.noise_variance)
            except (TypeError, ValueError):
                variance = math.nan
            if not (math.isfinite(variance) and variance >= 0.0):
                raise ModelError(f'noise_variance must be finite and >= 0, '
                                 f'got {self.noise_variance!r}')
            object.__setattr__(self, 'noise_variance', variance)

    @property
    def na(self) -> int:
        """Order of ``A``."""
        return len(self.a)

    @property
    def nb(self) -> int:
        """Return the number of ``B`` coefficients."""
        return len(self.b)

    def parameter_names(self, with_offset: bool = False) -> list[str]:
        """Names of the parameter vector, e.g. ``['a1', 'a2', 'b1', 'b2']`` (+ ``'c'``)."""
        names = [f'a{i + 1}' for i in range(self.na)] + [f'b{i + 1}' for i in range(self.nb)]
        return names + ['c'] if with_offset else names

    def parameter_vector(self, with_offset: bool = False) -> np.ndarray:
        """``[a1..a_na, b1..b_nb]`` (+ ``c``) as a float array."""
        values = self.a + self.b + ((self.offset,) if with_offset else ())
        return np.array(values, dtype=float)

    def with_parameters(self, theta: np.ndarray, with_offset: bool = False) -> ArxModel:
        """Return a copy with coefficients taken from a parameter vector (inverse of the above)."""
        theta = np.asarray(theta, dtype=float)
        expected = self.na + self.nb + (1 if with_offset else 0)
        if theta.shape != (expected,):
            raise ModelError(f'theta must have shape ({expected},), got {theta.shape}')
        offset = float(theta[-1]) if with_offset else self.offset
        return replace(self, a=tuple(theta[:self.na]),
                       b=tuple(theta[self.na:self.na + self.nb]), offset=offset)

    # -- polynomials -----------------------------------------------------------------------
    def a_polynomial(self) -> np.ndarray:
        """Coefficients of ``A(q^-1)`` in ascending powers of ``q^-1`` (leading 1)."""
        return np.concatenate(([1.0], self.a))

    def full_a_polynomial(self) -> np.ndarray:
        """``A(q^-1)`` times ``Δ`` when the model has an integrator, else ``A``."""
        poly = self.a_polynomial()
        return np.convolve(poly, [1.0, -1.0]) if self.integrator else poly

    def b_polynomial(self) -> np.ndarray:
        """``q^-d B(q^-1)`` in ascending powers of ``q^-1`` (leading zeros for the lags)."""
        return np.concatenate((np.zeros(1 + self.delay), self.b))

    def poles(self) -> np.ndarray:
        """Roots of ``z^n A(z^-1)`` (including ``z = 1`` for an integrator model)."""
        return np.roots(self.full_a_polynomial())

    def zeros(self) -> np.ndarray:
        """Return the roots of ``B``: the model's finite zeros, of ``b1 z^(nb-1) + ... + b_nb``."""
        return np.roots(self.b) if self.nb > 1 else np.array([])

    def dc_gain(self) -> float:
        """Return the static gain ``B(1)/A(1)`` [output / input unit]; ``inf`` if integrating."""
        a_sum = float(np.sum(self.full_a_polynomial()))
        b_sum = float(np.sum(self.b))
        if abs(a_sum) < 1e-15:
            return float('inf') if b_sum != 0 else float('nan')
        return b_sum / a_sum

    # -- time and frequency response -------------------------------------------------------
    def simulate(self, u: np.ndarray, y_initial: np.ndarray | None = None) -> np.ndarray:
        """
        Free-run (output-error) simulation for input deviations ``u`` [input unit].

        ``y_initial`` gives the first ``na`` (+1 with an integrator) outputs, which are used as
        the initial conditions; by default the model starts at rest at zero.
        """
        u = np.asarray(u, dtype=float)
        a_full = self.full_a_polynomial()
        b_full = self.b_polynomial()
        forcing = signal.lfilter(b_full, [1.0], u)
        if self.offset:
            forcing = forcing + self.offset
        if y_initial is None:
            return signal.lfilter([1.0], a_full, forcing)
        y0 = np.asarray(y_initial, dtype=float)
        n = len(a_full) - 1
        if y0.shape != (n,):
            raise ModelError(f'y_initial must have shape ({n},), got {y0.shape}')
        y = np.empty_like(forcing)
        y[:n] = y0
        history = y0[::-1].copy()  # y(k-1), y(k-2), ...
        if n == 0:
            return forcing
        zi = signal.lfiltic([1.0], a_full, history)
        y[n:], _ = signal.lfilter([1.0], a_full, forcing[n:], zi=zi)
        return y

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """
        One-step-ahead prediction (equation error) from measured ``y`` and inputs ``u``.

        Returns ``y_hat`` with ``y_hat[k] = y[k]`` for the first samples that lack history.
        """
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        if u.shape != y.shape:
            raise ModelError(f'u and y must have the same shape, got {u.shape} and {y.shape}')
        a_full = self.full_a_polynomial()
        b_full = self.b_polynomial()
        # y_hat = (1 - A) y + q^-d B u + c
        y_hat = (signal.lfilter(np.concatenate(([0.0], -a_full[1:])), [1.0], y)
                 + signal.lfilter(b_full, [1.0], u) + self.offset)
        start = max(len(a_full) - 1, len(b_full) - 1)
        y_hat[:start] = y[:start]
        return y_hat

    def frequency_response(self, frequencies_hz: np.ndarray) -> np.ndarray:
        """Complex frequency response ``q^-d B / A`` at the given frequencies [Hz]."""
        w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float) * self.sample_time
        _, h = signal.freqz(self.b_polynomial(), self.full_a_polynomial(), worN=w)
        return h

    def in_unit(self, output_unit: str) -> ArxModel:
        """Return the model with ``y`` in ``'rad'`` or ``'deg'`` (B, c, covariance, σ² scaled)."""
        if output_unit == self.output_unit:
            return self
        scale = np.degrees(1.0) if output_unit == 'deg' else np.radians(1.0)
        covariance = None
        if self.covariance is not None:
            n = self.covariance.shape[0]
            s = np.ones(n)
            s[self.na:] = scale
            covariance = self.covariance * np.outer(s, s)
        noise_variance = (None if self.noise_variance is None
                          else self.noise_variance * scale ** 2)
        return replace(self, b=tuple(v * scale for v in self.b), offset=self.offset * scale,
                       output_unit=output_unit, covariance=covariance,
                       noise_variance=noise_variance)
