"""Empirical frequency response from input/output data (Welch H1 estimate), beside the models'."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = ['EmpiricalResponse', 'estimate_frequency_response']


@dataclass(frozen=True)
class EmpiricalResponse:
    """
    A non-parametric frequency response estimate.

    Attributes
    ----------
    frequencies : numpy.ndarray
        Frequencies [Hz], 0 excluded.
    response : numpy.ndarray
        Complex ``Y/U`` [output unit per input unit] (rad/V for this project).
    coherence : numpy.ndarray
        Magnitude-squared coherence of ``u`` and ``y`` in [0, 1]; low values mark frequencies
        the input did not excite or where noise dominates.
    segment_length : int
        Samples per Welch segment (sets the resolution ``1 / (segment_length Ts)``).

    """

    frequencies: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    segment_length: int


def estimate_frequency_response(u: np.ndarray, y: np.ndarray, sample_time: float,
                                segment_length: int | None = None) -> EmpiricalResponse:
    r"""
    Welch's H1 estimate ``H(f) = P_uy(f) / P_uu(f)`` with linear detrending per segment.

    Parameters
    ----------
    u : numpy.ndarray
        Input samples (valve voltage deviation [V]); ``u(k)`` held over ``[t_k, t_(k+1))``.
    y : numpy.ndarray
        Output samples [rad], same length.
    sample_time : float
        ``Ts`` [s].
    segment_length : int, optional
        Welch segment length; by default the largest power of two not above ``len(u) / 3``
        (at least 16, at most 1024), i.e. 5 to 11 half-overlapping segments (at 100 Hz, 20 s
        of data resolve 0.2 Hz, where an integrating joint still has its gain).

    Notes
    -----
    With the ARX convention ``y(k+1)`` depends on ``u(k)`` (eq. 8), so this estimate is directly
    comparable with :meth:`pam_identify.arx.ArxModel.frequency_response`. The linear detrend
    removes the drift of an integrating plant from every segment.

    .. math:: \hat H(f) = \frac{\hat P_{uy}(f)}{\hat P_{uu}(f)}

    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f'u and y must be 1-D of the same length, got {u.shape} and {y.shape}')
    if segment_length is None:
        segment_length = int(min(1024, max(16, 2 ** int(np.floor(np.log2(max(u.size, 3) / 3))))))
    segment_length = min(segment_length, u.size)
    fs = 1.0 / sample_time
    options = {'fs': fs, 'nperseg': segment_length, 'detrend': 'linear'}
    freqs, p_uu = signal.welch(u, **options)
    _, p_uy = signal.csd(u, y, **options)
    _, coherence = signal.coherence(u, y, **options)
    keep = (freqs > 0) & (p_uu > 0)
    return EmpiricalResponse(frequencies=freqs[keep], response=p_uy[keep] / p_uu[keep],
                             coherence=coherence[keep], segment_length=segment_length)
