"""Generalized predictive control (Clarke, Mohtadi & Tuffs 1987), the default self-tuning law."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pam_control.carima import CarimaPredictor
from pam_control.law_common import (ControllerDiagnostics, VALVE_CENTRE, VALVE_MAX, VALVE_MIN,
                                    saturate)
from pam_control.polynomials import roots_inside
from pam_identify.arx import ArxModel
from pam_sim.parameters import ConfigError, spec, validate

__all__ = ['GpcConfig', 'GpcLaw']

_RAD_PER_DEG = math.pi / 180.0


@dataclass(frozen=True)
class GpcConfig:
    """GPC tuning; defaults are the ones that met the targets on the simulated PAM joint."""

    prediction_start: int = field(default=1, metadata=spec(
        'samples', 'N1, first predicted sample in the cost', 1, 100))
    horizon: int = field(default=25, metadata=spec(
        'samples', 'N2, last predicted sample in the cost', 1, 500))
    control_horizon: int = field(default=2, metadata=spec(
        'samples', 'Nu, number of future moves Δu optimised', 1, 50))
    move_weight: float = field(default=300.0, metadata=spec(
        'deg^2/V^2', 'λ, weight of Δu² against the squared tracking error in degrees',
        0.0, 1e9))
    observer: tuple[float, ...] = field(default=(-0.8,), metadata=spec(
        '', 't1.. of the observer polynomial T = 1 + t1 q^-1 + ... (roots inside the unit '
        'circle)', -10.0, 10.0))
    reference_alpha: float = field(default=0.955, metadata=spec(
        '', 'α, pole of Clarke et al.\'s first-order reference model, restarted at the measured '
        'output every sample, for the error left from the shaped reference (0: none)',
        0.0, 0.999))
    step_shaping: float = field(default=0.85, metadata=spec(
        '', 'β, pole of the prefilter (1 - β)^n / (1 - β q^-1)^n through which a reference step '
        'enters the shaped reference, known over the horizon (0: the step enters at once)',
        0.0, 0.999))
    step_shaping_order: int = field(default=2, metadata=spec(
        '', 'n, order of that prefilter (2: a shaped step starts with zero velocity)', 1, 4))
    step_threshold: float = field(default=0.02, metadata=spec(
        'rad', 'a reference increment per sample larger than this is a step: not anticipated '
        'from the preview; smaller ones are followed ahead of time', 0.0, 10.0))
    u_min: float = field(default=VALVE_MIN, metadata=spec('V', 'lowest output', 0.0, 10.0))
    u_max: float = field(default=VALVE_MAX, metadata=spec('V', 'highest output', 0.0, 10.0))
    hold_voltage: float = field(default=VALVE_CENTRE, metadata=spec(
        'V', 'output while no model is available (the valve\'s closed centre)', 0.0, 10.0))

    def __post_init__(self) -> None:
        validate(self)
        if self.prediction_start > self.horizon:
            raise ConfigError(f'prediction_start (N1 = {self.prediction_start}) must be <= '
                              f'horizon (N2 = {self.horizon})')
        if self.control_horizon > self.horizon - self.prediction_start + 1:
            raise ConfigError(f'control_horizon (Nu = {self.control_horizon}) must be <= '
                              f'N2 - N1 + 1 = {self.horizon - self.prediction_start + 1}')
        if not roots_inside([1.0, *self.observer]):
            raise ConfigError(f'observer T = 1 + {self.observer} q^-1.. must have its roots '
                              f'inside the unit circle')
        if self.u_min >= self.u_max:
            raise ConfigError(f'u_min ({self.u_min} V) must be < u_max ({self.u_max} V)')


class GpcLaw:
    r"""
    GPC on a CARIMA model with T-filter, reference preview and clipped, windup-free input.

    Notes
    -----
    At each sample GPC minimises (Clarke, Mohtadi & Tuffs, Automatica 23(2), 1987, eq. 5)

    .. math::

        J = \sum_{j=N_1}^{N_2} (\hat y(t+j) - w(t+j))^2 + λ \sum_{j=1}^{N_u} Δu(t+j-1)^2

    over ``Δu(t) .. Δu(t+Nu-1)``, with ``ŷ = f + G Δu`` (free response from
    :class:`~pam_control.carima.CarimaPredictor`, ``G`` the Toeplitz matrix of the step
    response) and applies the first move, ``Δu(t) = k (w - f)`` with ``k`` the first row of
    ``(GᵀG + λI)^{-1} Gᵀ``. ``k`` and ``k·free_map`` are computed only when the model changes.
    The reference trajectory over the horizon is

    .. math::

        w(t + j) = r_{eff}(t + j) + s(t + j) + α^j (y(t) - r(t) - s(t))

    ``r_eff`` is the previewed reference with its future *steps* (increments larger than
    ``step_threshold`` per sample) left out, so a smooth trajectory is followed ahead of time
    (preview) while a step is not anticipated. A step that has come enters through the
    prefilter ``(1 - β)^n / (1 - β q^-1)^n`` (``step_shaping``, ``step_shaping_order``):
    ``s = shaped - r`` starts at minus the step and decays with the prefilter's free motion,
    which is known over the whole horizon, so GPC follows a smooth, overshoot-free path to the
    new level instead of a jump (the set-point prefilter of two-degree-of-freedom predictive
    control: Soeterboek, *Predictive Control: A Unified Approach*, Prentice Hall 1992;
    Camacho & Bordons, *Model Predictive Control*, Springer 2004). What is left, the error of
    the output from the shaped reference, is approached at the rate ``α`` of Clarke et al.'s
    first-order reference model ``w(j) = α w(j-1) + (1 - α) r`` restarted at the measured
    output every sample. With ``β = 0`` (no shaping) this is Clarke et al.'s law: ``α`` then
    sets both how fast a step is taken and how hard the loop acts on the measured error;
    shaping the step lets ``α`` be chosen for the feedback alone (on the simulated PAM joint a
    slower ``α`` keeps the encoder's quantisation and noise from driving the valve, and the
    shaped step does not excite the joint's lightly damped mode, which GPC on a 3rd-order model
    cannot see on the heavy, high-friction plants). The output is clipped to ``[u_min, u_max]``
    and the *applied* ``Δu`` enters the prediction, which is the
    anti-windup. ``λ`` is given in deg²/V² and used as ``λ (π/180)²`` on the model in rad.

    """

    name = 'gpc'

    def __init__(self, config: GpcConfig | None = None) -> None:
        self.config = config if config is not None else GpcConfig()
        self._observer = np.array([1.0, *self.config.observer])
        self._t = [float(v) for v in self.config.observer]
        self._lambda = self.config.move_weight * _RAD_PER_DEG ** 2
        n2 = self.config.horizon
        #: w(j) = r_eff(j) + s(j) + α^j (y(t) - r(t) - s(t)), s = shaped - r: one dot product.
        self._alpha_powers = self.config.reference_alpha ** np.arange(1, n2 + 1)
        #: s(t + j) = shape[j - 1] @ [s(t), s(t-1), ..]: the free motion of the step prefilter.
        self._shape = self._shape_matrix(self.config.step_shaping,
                                         self.config.step_shaping_order, n2)
        self._shape_step = [float(v) for v in self._shape[0]]
        #: G[i, k] = g(N1 + i - k) (0 where the index is < 1), as indices into [0, g1, g2, ..].
        rows = np.arange(self.config.prediction_start, n2 + 1)[:, None]
        self._toeplitz_index = (rows - np.arange(self.config.control_horizon)[None, :]).clip(0)
        self._key: tuple | None = None
        self._n_y = 1
        self._n_u = 1
        self.reset()

    @staticmethod
    def _shape_matrix(beta: float, order: int, horizon: int) -> np.ndarray:
        """Rows j = 1..N2: ``s(t + j)`` of ``(1 - β q^-1)^n s = 0`` from ``s(t) .. s(t-n+1)``."""
        poly = np.poly(np.full(order, beta))
        phi = np.zeros((order, order))
        phi[0] = -poly[1:]
        phi[1:, :-1] = np.eye(order - 1)
        rows = np.empty((horizon, order))
        power = np.eye(order)
        for j in range(horizon):
            power = phi @ power
            rows[j] = power[0]
        return rows

    def reset(self) -> None:
        """Forget the filtered history and the last move (the next call starts at rest)."""
        self._y_f: list[float] | None = None
        self._y_seen = math.nan                        # the last finite reading [rad]
        self._deviation: list[float] | None = None    # s(t-1) .. s(t-n): shaped - r
        self._r_last = math.nan
        self._du_f: list[float] = []
        self._u_last = self.config.hold_voltage
        self._u_before = self.config.hold_voltage
        self.diagnostics = ControllerDiagnostics(0.0, self._u_last, False, False, self.name,
                                                 model_ready=False)

    @property
    def last_output(self) -> float:
        """Voltage [V] the law assumes is applied over the current period."""
        return self._u_last

    def record_applied(self, u: float) -> None:
        """Tell the law that ``u`` [V] (not its own output) is applied over this period."""
        self._u_last = float(u)

    def observe(self, y: float) -> None:
        """
        Advance the filtered history with ``y(t)`` [rad] and the applied move, no output.

        A law that uses GPC as its fallback calls this on the samples it computes itself, then
        :meth:`record_applied`, so a switch to GPC is bumpless.
        """
        self._advance(y)
        self._u_before = self._u_last

    def prepare(self, model: ArxModel) -> None:
        """Build the predictor and gains for ``model`` now (a no-op for the model in use)."""
        key = (model.a, model.b, model.delay, model.integrator, model.output_unit)
        if key == self._key:
            return
        model_rad = model.in_unit('rad')
        c = self.config
        predictor = CarimaPredictor(model_rad, self._observer, c.horizon)
        n1, n2, nu = c.prediction_start, c.horizon, c.control_horizon
        g = predictor.step_response
        if nu == 1:
            column = g[n1 - 1:n2]
            gain = column / (float(column @ column) + self._lambda)
        elif nu == 2:
            # The first row of (GᵀG + λI)⁻¹Gᵀ in closed form (the default Nu; a 2x2 solve
            # through LAPACK costs more than the rest of the rebuild).
            big_g = np.concatenate(([0.0], g))[self._toeplitz_index]
            first, second = big_g[:, 0], big_g[:, 1]
            m11 = float(first @ first) + self._lambda
            m12 = float(first @ second)
            m22 = float(second @ second) + self._lambda
            gain = (m22 * first - m12 * second) / (m11 * m22 - m12 * m12)
        else:
            big_g = np.concatenate(([0.0], g))[self._toeplitz_index]
            gain = np.linalg.solve(big_g.T @ big_g + self._lambda * np.eye(nu), big_g.T)[0]
        if not np.all(np.isfinite(gain)):     # λ = 0 and a model with no gain over N1..N2
            raise ArithmeticError(f'GPC gains are not finite for this model (b = {model.b}, '
                                  f'move_weight {c.move_weight}): no output to compute')
        full_gain = np.zeros(n2)
        full_gain[n1 - 1:] = gain
        self._gain_free = full_gain @ predictor.free_map
        self._gain_alpha = float(full_gain @ self._alpha_powers)
        self._gain_shape = [float(v) for v in full_gain @ self._shape]
        self._gain_sum = float(full_gain.sum())
        self._gain_tail = np.cumsum(full_gain[::-1])[::-1]
        self._n_y = predictor.n_y
        self._n_u = predictor.n_u
        self._key = key
        if self._y_f is not None and len(self._y_f) < self._n_y:    # a longer model
            self._y_f += [self._y_f[-1]] * (self._n_y - len(self._y_f))
        if len(self._du_f) < self._n_u:
            self._du_f += [0.0] * (self._n_u - len(self._du_f))

    def _advance(self, y: float) -> None:
        self._y_seen = y
        t = self._t
        if self._y_f is None:
            steady = y / (1.0 + sum(t))
            self._y_f = [steady] * max(len(t) + 1, self._n_y)
            self._du_f = [0.0] * max(len(t), self._n_u)
            return
        du = self._u_last - self._u_before
        du_f = du - sum(ti * v for ti, v in zip(t, self._du_f))
        self._du_f.insert(0, du_f)
        self._du_f.pop()
        y_f = y - sum(ti * v for ti, v in zip(t, self._y_f))
        self._y_f.insert(0, y_f)
        self._y_f.pop()

    def _shaped_deviation(self, r0: float) -> list[float]:
        """``[s(t), .., s(t-n+1)]``: shaped reference minus ``r`` at this sample and before."""
        c = self.config
        step = r0 - self._r_last
        self._r_last = r0
        deviation = self._deviation
        if deviation is None:
            deviation = [0.0] * c.step_shaping_order
        elif abs(step) > c.step_threshold:
            deviation = [d - step for d in deviation]
        now = sum(p * d for p, d in zip(self._shape_step, deviation))
        self._deviation = [now] + deviation[:-1]
        return self._deviation

    def compute(self, y: float, reference: np.ndarray, model: ArxModel | None) -> float:
        """Valve voltage [V] for the angle ``y`` [rad] and ``reference[i] = r(t_k + i·Ts)``."""
        y = float(y)
        c = self.config
        r0 = float(reference[0])
        if not math.isfinite(y):
            if self._y_f is not None:     # the last reading stands in: the history stays aligned
                self._advance(self._y_seen)
            self.diagnostics = ControllerDiagnostics(r0 - y, self._u_last, False, False,
                                                     self.name, model_ready=model is not None)
            self._u_before = self._u_last
            return self._u_last
        if model is None:
            self._advance(y)
            self._u_before = self._u_last
            self._u_last = c.hold_voltage
            self.diagnostics = ControllerDiagnostics(r0 - y, c.hold_voltage, False, False,
                                                     self.name, model_ready=False)
            return c.hold_voltage
        self.prepare(model)
        self._advance(y)
        state = np.array(self._y_f[:self._n_y] + self._du_f[:self._n_u])
        n2 = c.horizon
        ref = np.asarray(reference, dtype=float)
        if len(ref) < n2 + 1:
            ref = np.concatenate((ref, np.full(n2 + 1 - len(ref), ref[-1])))
        ref = ref[:n2 + 1]
        increments = np.diff(ref)
        smooth = np.where(np.abs(increments) <= c.step_threshold, increments, 0.0)
        shaped = self._shaped_deviation(r0)
        target = (self._gain_sum * r0 + float(self._gain_tail @ smooth)
                  + sum(g * v for g, v in zip(self._gain_shape, shaped))
                  + self._gain_alpha * (y - r0 - shaped[0]))
        du = target - float(self._gain_free @ state)
        raw = self._u_last + du
        u = saturate(raw, c.u_min, c.u_max)
        self._u_before = self._u_last
        self._u_last = u
        self.diagnostics = ControllerDiagnostics(r0 - y, raw, u != raw, False, self.name)
        return u
