"""CARIMA predictor of GPC: free-response map and step response, built once per model."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import signal

from pam_identify.arx import ArxModel

__all__ = ['CarimaPredictor']


@lru_cache(maxsize=16)
def _shift_skeleton(n_y: int, n_u: int) -> np.ndarray:
    """Return the constant part of the state transition: the two shift registers of ``s``."""
    size = n_y + n_u
    phi = np.zeros((size, size))
    phi[1:n_y, :n_y - 1] = np.eye(n_y - 1)
    if n_u > 1:
        phi[n_y + 1:, n_y:size - 1] = np.eye(n_u - 1)
    phi.setflags(write=False)
    return phi


class CarimaPredictor:
    """
    The j-step-ahead predictions of GPC (Clarke, Mohtadi & Tuffs 1987) for one model.

    Parameters
    ----------
    model : ArxModel
        In rad. Its full denominator ``A_m`` (``A·Δ`` for an integrator model) and
        ``q^-1-d B`` give the plant ``A_m y = q^-1-d B u``; the CARIMA model is
        ``Ã y(t) = q^-1-d B Δu(t) + T e(t)`` with ``Ã = A_m Δ``. The offset ``c`` vanishes
        under ``Δ``: integral action comes from the model's structure.
    observer : numpy.ndarray
        ``T(q^-1)`` (monic, roots inside the unit circle).
    horizon : int
        ``N2``, the last predicted sample.

    Notes
    -----
    With ``y_f = y / T`` and ``Δu_f = Δu / T`` the CARIMA model reads
    ``Ã y_f = q^-1-d B Δu_f + e``, so the free response (``Δu(t + j) = 0`` for ``j >= 0``) is
    the filtered model run forward from the filtered past, with ``ŷ = T y_f`` (Clarke et al.,
    part II, §3). It is linear in the state ``s = [y_f(t) .. y_f(t-n_y+1), Δu_f(t-1) ..
    Δu_f(t-n_u)]``: ``f_j = h Φ^j s``. Row ``j`` of :attr:`free_map` is ``h Φ^j``, so at run
    time the free response costs one matrix-vector product. The forced part uses the plant's
    step response ``g_j`` and needs no ``T``.

    """

    def __init__(self, model: ArxModel, observer: np.ndarray, horizon: int) -> None:
        a_m = model.full_a_polynomial()
        a_tilde = np.convolve(a_m, [1.0, -1.0])
        b_poly = model.b_polynomial()      # [0]*(1+d) + b: the lag of b1 included
        t_poly = np.asarray(observer, dtype=float)
        n = len(a_tilde) - 1
        nt = len(t_poly) - 1
        nbp = len(b_poly)
        self.n_y = max(n, nt + 1)
        self.n_u = max(nbp - 2, nt, 1)
        size = self.n_y + self.n_u
        # transition of s under zero future Δu
        du_row = np.zeros(size)                    # Δu_f(t) = -Σ t_i Δu_f(t-i)
        du_row[self.n_y:self.n_y + nt] = -t_poly[1:]
        y_row = np.zeros(size)                     # y_f(t+1)
        y_row[:n] = -a_tilde[1:]
        if nbp > 1:
            y_row += b_poly[1] * du_row
        for i in range(2, nbp):                    # Δu_f(t+1-i) = state entry i-2 of the u part
            y_row[self.n_y + i - 2] += b_poly[i]
        phi = _shift_skeleton(self.n_y, self.n_u).copy()
        phi[0] = y_row
        phi[self.n_y] = du_row
        h = np.zeros(size)
        h[:nt + 1] = t_poly
        # rows[j-1] = h Φ^j by doubling: rows[k:2k] = rows[:k] Φ^k (log2(N2) products)
        rows = np.empty((horizon, size))
        rows[0] = h @ phi
        power = phi
        done = 1
        while done < horizon:
            count = min(done, horizon - done)
            rows[done:done + count] = rows[:count] @ power
            done += count
            if done < horizon:
                power = power @ power
        #: ``free_map[j-1] @ s`` is the free response ``f(t + j)``, j = 1..N2.
        self.free_map = rows
        #: Step response ``g_j`` of ``q^-1-d B / A_m``, j = 1..N2.
        self.step_response = self._step_response(a_m, b_poly, horizon)
        self.observer = t_poly

    @staticmethod
    def _step_response(a_m: np.ndarray, b_poly: np.ndarray, horizon: int) -> np.ndarray:
        return signal.lfilter(b_poly, a_m, np.ones(horizon + 1))[1:]
