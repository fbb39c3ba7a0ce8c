"""The paper's minimum variance controller (eqs. 21–32), which refuses to cancel a bad zero."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pam_control.gpc import GpcConfig, GpcLaw
from pam_control.law_common import ControllerDiagnostics, VALVE_MAX, VALVE_MIN, saturate
from pam_control.polynomials import diophantine, polynomial_zeros
from pam_identify.arx import ArxModel
from pam_sim.parameters import ConfigError, spec, validate

__all__ = ['MvcConfig', 'MvcLaw', 'cancellation_problem']

_HISTORY = 64   # samples of y and u kept (more than any F or E·B needs)


@dataclass(frozen=True)
class MvcConfig:
    """Settings of the paper's MVC and of its refusal to cancel an unstable zero of ``B``."""

    zero_margin: float = field(default=0.02, metadata=spec(
        '', 'a zero of B with |z| >= 1 - zero_margin is not cancelled', 0.0, 0.5))
    min_b0_ratio: float = field(default=0.05, metadata=spec(
        '', '|b0| < min_b0_ratio * ||B|| counts as a vanishing b0 (not divided by)', 0.0, 1.0))
    mvc_strict: bool = field(default=False, metadata=spec(
        '', 'apply the literal law even when it cancels an unstable zero (shows it diverge)'))
    u_min: float = field(default=VALVE_MIN, metadata=spec('V', 'lowest output', 0.0, 10.0))
    u_max: float = field(default=VALVE_MAX, metadata=spec('V', 'highest output', 0.0, 10.0))

    def __post_init__(self) -> None:
        validate(self)
        if self.u_min >= self.u_max:
            raise ConfigError(f'u_min ({self.u_min} V) must be < u_max ({self.u_max} V)')


def cancellation_problem(model: ArxModel, config: MvcConfig) -> str | None:
    """
    Why MVC must not cancel ``B`` of ``model`` (a reason string), or None when it may.

    ``B`` in the MVC naming is ``b0 + b1 q^-1 + ...`` (our ``b1, b2, ...``; arx.py).
    """
    b = np.asarray(model.b)
    norm = float(np.linalg.norm(b))
    if norm == 0.0 or abs(b[0]) < config.min_b0_ratio * norm:
        return f'b0 = {b[0]:.3g} vanishes against ||B|| = {norm:.3g}'
    zeros = polynomial_zeros(b)
    outside = zeros[np.abs(zeros) >= 1.0 - config.zero_margin]
    if outside.size:
        return f'B has a zero at {complex(outside[0]):.3g}, on or outside the unit circle'
    return None


class MvcLaw:
    """
    Minimum variance control (eqs. 21–32) for any delay, with a GPC fallback.

    Parameters
    ----------
    config : MvcConfig
    fallback : GpcConfig, optional
        Tuning of the GPC used when ``B`` must not be cancelled.

    Notes
    -----
    With ``C = 1`` (an ARX process) the law of eqs. 22, 27–29 is, for ``d = 0``,
    ``R = B/b0``, ``S = q(1 - A)/b0``, ``T = 1/b0``: ``B u(k) = q(A - 1) y(k) + r(k+1)``, so
    that ``y(k+1) = r(k+1)`` (eq. 30). For ``d > 0`` the same choice ``P_d = B/b0`` in eq. 25
    with ``1 = E A + q^{-d-1} F`` (``E`` of degree ``d``) gives ``R = E B/b0``, ``S = F/b0``:
    the ``d+1``-step predictor ``y(k+d+1) = F y(k) + E B u(k) + E(1) c`` set equal to
    ``r(k+d+1)``. ``A`` is ``A·Δ`` for an integrator model. The past inputs in the law are the
    applied, saturated ones (anti-windup). The law cancels ``B``: when
    :func:`cancellation_problem` finds a zero of ``B`` on or outside the unit circle or a
    vanishing ``b0`` it uses GPC instead and reports ``fallback=True``, unless ``mvc_strict``.

    """

    name = 'mvc'

    def __init__(self, config: MvcConfig | None = None,
                 fallback: GpcConfig | None = None) -> None:
        self.config = config if config is not None else MvcConfig()
        self._fallback = GpcLaw(fallback if fallback is not None else GpcConfig(
            u_min=self.config.u_min, u_max=self.config.u_max))
        self._key: tuple | None = None
        self._f: list[float] = []
        self._eb_rest: list[float] = []
        self.reset()

    def reset(self) -> None:
        """Forget the output and input history."""
        self._fallback.reset()
        self._y_hist: list[float] = []          # y(k), y(k-1), ... in rad
        self._u_hist: list[float] = []          # u(k-1), u(k-2), ... applied [V]
        self.diagnostics = ControllerDiagnostics(0.0, self._fallback.last_output, False, False,
                                                 self.name, model_ready=False)
        self.problem: str | None = None

    def prepare(self, model: ArxModel) -> None:
        """Solve eq. 22 and check the zeros of B for ``model`` now (and the fallback's gains)."""
        self._prepare_own(model)
        if self.problem is not None and not self.config.mvc_strict:
            self._fallback.prepare(model)

    def _prepare_own(self, model: ArxModel) -> None:
        key = (model.a, model.b, model.delay, model.integrator, model.output_unit, model.offset)
        if key == self._key:
            return
        model_rad = model.in_unit('rad')
        steps = model.delay + 1
        e, f = diophantine(model_rad.full_a_polynomial(), steps)
        self._f = [float(v) for v in f]
        eb = np.convolve(e, model_rad.b)
        self._b0 = float(eb[0])
        self._eb_rest = [float(v) for v in eb[1:]]
        self._offset_term = float(np.sum(e)) * model_rad.offset
        self._input_offset = model.input_offset
        self._steps = steps
        self.problem = cancellation_problem(model, self.config)
        self._key = key

    def compute(self, y: float, reference: np.ndarray, model: ArxModel | None) -> float:
        """Valve voltage [V] for the angle ``y`` [rad] and ``reference[i] = r(t_k + i·Ts)``."""
        y = float(y)
        c = self.config
        r0 = float(reference[0])
        if model is None or not math.isfinite(y):
            u = self._fallback.compute(y, reference, None)
            if math.isfinite(y):
                self._push(self._y_hist, y)
            elif self._y_hist:        # a missing reading: the last one, so y and u stay aligned
                self._push(self._y_hist, self._y_hist[0])
            self._push(self._u_hist, u)
            self.diagnostics = ControllerDiagnostics(r0 - y, u, False, False, self.name,
                                                     model_ready=False)
            return u
        self.prepare(model)
        self._push(self._y_hist, y)
        if self.problem is not None and not c.mvc_strict:
            u = self._fallback.compute(y, reference, model)
            self._push(self._u_hist, u)
            self.diagnostics = ControllerDiagnostics(
                r0 - y, self._fallback.diagnostics.u_unsaturated,
                self._fallback.diagnostics.saturated, True, self.name)
            return u
        self._fallback.observe(y)
        index = min(self._steps, len(reference) - 1)
        target = float(reference[index]) - self._offset_term
        y_hist = self._y_hist + [y] * (len(self._f) - len(self._y_hist))
        u_hist = self._u_hist + [self._input_offset] * (len(self._eb_rest) - len(self._u_hist))
        target -= sum(fi * yi for fi, yi in zip(self._f, y_hist))
        target -= sum(bi * (ui - self._input_offset) for bi, ui in zip(self._eb_rest, u_hist))
        raw = self._input_offset + target / self._b0 if self._b0 != 0.0 else math.nan
        u = saturate(raw, c.u_min, c.u_max)
        self._fallback.record_applied(u)
        self._push(self._u_hist, u)
        self.diagnostics = ControllerDiagnostics(r0 - y, raw, u != raw, False, self.name)
        return u

    @staticmethod
    def _push(history: list[float], value: float) -> None:
        history.insert(0, value)
        if len(history) > _HISTORY:
            history.pop()
