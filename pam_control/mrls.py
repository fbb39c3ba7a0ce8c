"""Online ARX estimation: the paper's MRLS with adaptive directional forgetting (eqs. 13–20)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pam_control.polynomials import roots_inside
from pam_identify.arx import ArxModel
from pam_sim.parameters import spec, validate

__all__ = ['ENCODER_QUANTUM', 'MrlsConfig', 'EstimatorDiagnostics', 'MrlsEstimator']

#: Largest plausibility bound a configuration may give (max_abs_output, max_abs_input): the
#: squares and products of eqs. 13–20 stay finite for samples below it.
MAX_ABS_SAMPLE = 1e150

#: One encoder pulse of the joint (3600 pulses/rev, single edge) [rad].
ENCODER_QUANTUM = 2.0 * math.pi / 3600.0


@dataclass(frozen=True)
class MrlsConfig:
    """
    Settings of :class:`MrlsEstimator` (initial values after Bobál et al. 2005, §3.3).

    The initial covariance ``C0`` of eqs. 13–15 is the *unnormalised* ``(ΦᵀΦ)⁻¹``, while a
    model file holds the parameter covariance ``σ² (ΦᵀΦ)⁻¹`` of least squares. Rule, first
    match wins:

    1. the initial model has ``covariance`` and ``noise_variance > 0`` (``pam_identify --out``
       writes both): ``C0 = covariance / noise_variance``;
    2. it has ``covariance`` only (a hand-written file): ``C0 = covariance · covariance_scale``,
       ``covariance_scale`` being ``1/σ²`` per rad² (the default: ``σ²`` = one encoder quantum
       squared, about the joint's equation-error variance);
    3. no covariance: ``C0 = initial_covariance · I``.

    """

    forgetting: str = field(default='adaptive', metadata=spec(
        '', "adaptive: Kulhavý's directional forgetting (eqs. 13–20); fixed: exponential "
        'forgetting with forgetting_factor (the paper\'s 0.97 / 0.99 runs); none: plain RLS '
        '(eqs. 11–12)', choices=('adaptive', 'fixed', 'none')))
    forgetting_factor: float = field(default=0.99, metadata=spec(
        '', 'exponential forgetting factor λ for forgetting=fixed', 0.5, 1.0))
    rho: float = field(default=0.99, metadata=spec(
        '', 'ρ of eq. 17 (adaptive forgetting)', 0.0, 1.0))
    nu0: float = field(default=1e-6, metadata=spec(
        '', 'initial ν of eq. 18 (adaptive forgetting)', 0.0, 1e6))
    lambda0: float = field(default=1e-3, metadata=spec(
        '', 'initial λ of eq. 20 (adaptive forgetting), in output unit squared', 0.0, 1e6,
        exclusive_minimum=True))
    phi0: float = field(default=1.0, metadata=spec(
        '', 'initial forgetting coefficient φ of eq. 17', 0.0, 1.0, exclusive_minimum=True))
    initial_covariance: float = field(default=1e3, metadata=spec(
        '', 'C0 = initial_covariance·I when the initial model carries no covariance', 0.0, 1e12,
        exclusive_minimum=True))
    covariance_scale: float = field(default=1.0 / ENCODER_QUANTUM ** 2, metadata=spec(
        '1/rad^2', "1/σ² for an initial model with a covariance but no noise_variance "
        '(C0 = covariance·covariance_scale; with noise_variance C0 = covariance/noise_variance): '
        'least squares gives σ²(ΦᵀΦ)⁻¹, eqs. 13–15 want (ΦᵀΦ)⁻¹; the default is 1/(one encoder '
        'quantum)², about σ² of the joint\'s equation error (1: as given, for a model in rad; '
        'for a model in deg the factor is divided by (180/π)²)',
        0.0, 1e12, exclusive_minimum=True))
    max_covariance_trace: float = field(default=1e6, metadata=spec(
        '', 'upper bound on trace(C); C is scaled down when it grows beyond it (fixed '
        'forgetting without excitation winds C up to it; at 1e15 rounding made C indefinite)',
        0.0, 1e10, exclusive_minimum=True))
    dead_zone: float = field(default=1.5 * ENCODER_QUANTUM, metadata=spec(
        'rad', 'no update while |prediction error| <= dead_zone (encoder quantisation, '
        '1 quantum = 2π/3600 rad)', 0.0, 1.0))
    estimate_offset: bool = field(default=False, metadata=spec(
        '', 'estimate the constant term c (regressor 1)'))
    project_gain_sign: bool = field(default=True, metadata=spec(
        '', "keep the sign of B(1) (the model's gain sign) of the initial model"))
    max_prediction_error: float = field(default=1.0, metadata=spec(
        'rad', 'a sample whose one-step prediction error exceeds this is an outlier and skipped',
        0.0, 1e300, exclusive_minimum=True))
    max_abs_output: float = field(default=2.0 * math.pi, metadata=spec(
        'rad', 'a sample with |y| beyond this is physically implausible for the joint (more '
        'than a turn): rejected before any arithmetic and left out of the regressor history',
        0.0, MAX_ABS_SAMPLE, exclusive_minimum=True))
    max_abs_input: float = field(default=10.0, metadata=spec(
        'V', '|u - input_offset| beyond this is no valve voltage (the valve takes 0..10 V): '
        'rejected before any arithmetic and left out of the regressor history',
        0.0, MAX_ABS_SAMPLE, exclusive_minimum=True))
    max_abs_parameter: float = field(default=1e6, metadata=spec(
        '', 'an estimate with a coefficient beyond this magnitude has diverged and is reset',
        0.0, 1e15, exclusive_minimum=True))
    max_pole_radius: float = field(default=1.0, metadata=spec(
        '', "keep A's roots (not AΔ's) inside this radius when the initial model has them there",
        0.1, 2.0))

    def __post_init__(self) -> None:
        validate(self)


@dataclass
class EstimatorDiagnostics:
    """What the estimator did so far (published on ``mrls_diagnostics``)."""

    prediction_error: float     # output unit of the model (rad by default)
    forgetting: float           # φ for the next update (adaptive, eq. 17) or λ (fixed) or 1
    covariance_trace: float
    lambda_: float              # λ_k of eq. 20
    nu: float                   # ν_k of eq. 18
    updates: int                # parameter updates done
    skipped_nonfinite: int      # samples that were NaN or infinite
    dead_zone_skips: int        # samples inside the dead zone
    projections: int            # updates pulled back into the admissible region
    resets: int                 # diverged estimates reset to the last good one
    outlier_skips: int = 0      # samples with |prediction error| > max_prediction_error
    implausible_skips: int = 0  # finite samples beyond max_abs_output / max_abs_input


#: The estimator's counters (EstimatorDiagnostics' integer fields), as attributes.
_COUNTERS = ('_updates', '_skipped_nonfinite', '_dead_zone_skips', '_projections', '_resets',
             '_outlier_skips', '_implausible_skips')


class MrlsEstimator:
    r"""
    Recursive ARX estimator with the paper's MRLS (eqs. 13–20) and its protections.

    Parameters
    ----------
    initial_model : ArxModel
        Structure (orders, delay, integrator) and start estimate; its ``covariance`` (over
        ``[a, b, (c)]``) and ``noise_variance`` give the initial ``C`` by the rule of
        :class:`MrlsConfig`.
    config : MrlsConfig
        Forgetting law and protections.

    Notes
    -----
    Regressor of eq. 9, ``Φ_k = [-y_{k-1} .. -y_{k-na}, u_{k-d-1} .. u_{k-d-nb}, (1)]`` with
    ``u`` the valve voltage minus ``input_offset``; for an integrator model the same with
    ``Δy`` in place of ``y`` (the regression of ``A Δy = q^-d B u + c``).

    Adaptive directional forgetting (Kulhavý 1987) in the form of Bobál, Böhm, Fessl, Macháček,
    *Digital Self-tuning Controllers*, Springer 2005, §3.3, in the order of its listing 3.3
    (``identdf``): the forgetting factor of a step is the one computed at the end of the step
    before, from that step's ``ξ``, ``ν`` and ``η`` — the paper's subscripts ``k−1`` in eq. 17
    and ``λ_k`` in eq. 19. With ``ê = y_k − Θᵀ_{k−1} Φ_k`` and ``ξ = Φᵀ_k C_{k−1} Φ_k``
    (eq. 14),

    .. math::

        Θ_k = Θ_{k−1} + \frac{C_{k−1} Φ_k}{1 + ξ} ê                                (13)

        ε = φ_k − \frac{1 − φ_k}{ξ}                                               (16)

        C_k = C_{k−1} − \frac{C_{k−1} Φ Φᵀ C_{k−1}}{ε^{-1} + ξ}                   (15)

        λ_k = φ_k (λ_{k−1} + ê² / (1 + ξ)), \quad ν_k = φ_k (ν_{k−1} + 1)         (20, 18)

        η = ê² / λ_k                                                              (19)

        φ_{k+1} = 1 / \{1 + (1 + ρ) [\ln(1 + ξ) + ((ν_k + 1) η / (1 + ξ + η) − 1)
        ξ / (1 + ξ)]\}                                                            (17)

    with ``φ_1 = phi0``. Eq. 16 takes this step's ``ξ`` (the direction ``Φ_k`` that ``C`` is
    updated along), as the listing does; eq. 17 is the paper's (and the book's eq. 3.47) form,
    not the variant of the STCSL toolbox's ``sid.m``. Ordered this way the estimate re-converges
    after an abrupt change of the plant about ten times sooner than with ``φ`` computed from
    the current error and used at once (test_mrls).

    When ``ξ = 0`` (a zero regressor, nothing to learn) the sample is skipped. Eq. 15 is
    evaluated as ``C − ε/(φ(1 + ξ)) CΦΦᵀC`` (the same value, since
    ``(ε^{-1} + ξ) ε = φ(1 + ξ)``), which needs no division by ``ε`` and keeps ``C`` positive
    definite for ``φ > 0``. ``C`` stays exactly symmetric because it is only changed by
    symmetric rank-one terms and scalings; its trace is capped at ``max_covariance_trace``.

    :attr:`model` reports ``covariance = σ² C`` with ``noise_variance = σ²``, the ``σ²`` the
    start covariance was divided by (the initial model's ``noise_variance``, else
    ``1/covariance_scale``), so a new estimator built from it goes on from the same ``C``
    whatever its configuration.

    """

    def __init__(self, initial_model: ArxModel, config: MrlsConfig | None = None) -> None:
        self.config = config if config is not None else MrlsConfig()
        self._template = initial_model
        self._with_offset = self.config.estimate_offset
        self._na = initial_model.na
        self._nb = initial_model.nb
        self._delay = initial_model.delay
        self._integrator = initial_model.integrator
        self._input_offset = initial_model.input_offset
        self._scale = 1.0 if initial_model.output_unit == 'rad' else math.degrees(1.0)
        self._dead_zone = self.config.dead_zone * self._scale
        self._max_error = self.config.max_prediction_error * self._scale
        self._max_output = self.config.max_abs_output
        self._max_input = self.config.max_abs_input
        n = self._na + self._nb + (1 if self._with_offset else 0)
        self._n = n
        self._theta0 = initial_model.parameter_vector(self._with_offset)
        #: c of the initial model, part of every prediction while it is not estimated
        self._fixed_offset = 0.0 if self._with_offset else initial_model.offset
        variance = initial_model.noise_variance
        # σ² [output unit²] of C = covariance / σ²; covariance_scale is per rad².
        self._noise_variance = variance if variance is not None and variance > 0.0 else (
            self._scale ** 2 / self.config.covariance_scale)
        self._covariance0 = self._initial_covariance(initial_model)
        b_sum = float(np.sum(initial_model.b))
        self._gain_sign = math.copysign(1.0, b_sum) if (
            self.config.project_gain_sign and b_sum != 0.0) else 0.0
        #: B(1)·sign as a dot product with θ (the projection's gain-sign test).
        self._gain_mask = np.zeros(n)
        self._gain_mask[self._na:self._na + self._nb] = self._gain_sign
        self._max_norm2 = self.config.max_abs_parameter ** 2
        self._check_poles = roots_inside(initial_model.a_polynomial(),
                                         self.config.max_pole_radius)
        self.reset()

    def _initial_covariance(self, model: ArxModel) -> np.ndarray:
        identity = np.eye(self._n) * self.config.initial_covariance
        if model.covariance is None:
            return identity
        given = np.asarray(model.covariance, dtype=float) / self._noise_variance
        m = self._na + self._nb
        if given.shape == (self._n, self._n):
            covariance = given.copy()
        elif given.shape == (m + 1, m + 1) and not self._with_offset:
            covariance = given[:m, :m].copy()
        elif given.shape == (m, m) and self._with_offset:
            covariance = identity
            covariance[:m, :m] = given
        else:
            raise ValueError(f'initial model covariance has shape {given.shape}, expected '
                             f'({self._n}, {self._n})')
        if not np.all(np.isfinite(covariance)):
            return identity
        return 0.5 * (covariance + covariance.T)

    def reset(self) -> None:
        """Back to the initial model and covariance, with empty regressor history and counters."""
        self.restart_estimate()
        # regressor: [-y or -Δy lags (na)] + [u lags (nb + delay)]; newest first.
        self._y_lags = [math.nan] * self._na
        self._u_lags = [math.nan] * (self._nb + self._delay)
        self._y_last = math.nan
        self._error = 0.0
        self._updates = 0
        self._skipped_nonfinite = 0
        self._dead_zone_skips = 0
        self._projections = 0
        self._resets = 0
        self._outlier_skips = 0
        self._implausible_skips = 0

    def restart_estimate(self) -> None:
        """
        Back to the initial model and covariance, and φ0, λ0, ν0 of the forgetting (eqs. 17-20).

        The regressor history and the counters are kept: the next sample updates from the
        initial model at once (``mrls_estimator``'s ``~/reset`` service).
        """
        self._theta = self._theta0.copy()
        self._covariance = self._covariance0.copy()
        self._phi_f = self.config.phi0
        self._lambda = self.config.lambda0
        self._nu = self.config.nu0
        self._good = (self._theta, self._covariance, self._phi_f, self._lambda, self._nu)
        self._model_cache: ArxModel | None = None

    def reconfigured(self, config: MrlsConfig) -> MrlsEstimator:
        """
        Return an estimator with ``config`` that goes on from this one.

        It keeps the initial model (its :meth:`reset` returns there, its projection tests the
        same gain sign and poles), the current estimate, ``C`` and ``σ²``, the last good state,
        the regressor history and the counters; the forgetting state φ, λ, ν (eqs. 17–20)
        goes on too, except a part whose start value (``phi0``, ``lambda0``, ``nu0``) ``config``
        changes: that part starts again from it. Turning ``estimate_offset`` on or off changes
        the length of θ: the new estimator goes on from the current model (its offset and
        ``C`` carried over, ``c`` added or dropped), with the history, forgetting state and
        counters kept all the same; its initial model stays the one this estimator was started
        from, with ``c`` added or dropped.
        """
        same_size = config.estimate_offset == self.config.estimate_offset
        other = MrlsEstimator(self._template, config)
        source = self if same_size else MrlsEstimator(self.model, config)
        other._theta = source._theta.copy()
        other._covariance = source._covariance.copy()
        other._noise_variance = source._noise_variance
        old = self.config
        other._phi_f = self._phi_f if config.phi0 == old.phi0 else config.phi0
        other._lambda = self._lambda if config.lambda0 == old.lambda0 else config.lambda0
        other._nu = self._nu if config.nu0 == old.nu0 else config.nu0
        other._good = self._good if same_size else (
            other._theta, other._covariance, other._phi_f, other._lambda, other._nu)
        other._y_lags = list(self._y_lags)
        other._u_lags = list(self._u_lags)
        other._y_last = self._y_last
        other._error = self._error
        for counter in _COUNTERS:
            setattr(other, counter, getattr(self, counter))
        return other

    def break_history(self) -> None:
        """
        Forget the regressor history: a sample or the input before it is missing.

        The estimate, ``C``, the forgetting state and the counters are kept; no update is made
        until ``na + nb + d`` consecutive samples have rebuilt the regressor (eq. 9).
        """
        self._y_lags = [math.nan] * self._na
        self._u_lags = [math.nan] * (self._nb + self._delay)
        self._y_last = math.nan

    # -- public interface ----------------------------------------------------------------------
    def update(self, y: float, u: float) -> bool:
        """
        Feed one sample; return True when the parameter estimate changed.

        A NaN or infinite value is counted in ``skipped_nonfinite``, a finite but implausible
        one (``|y| > max_abs_output``, ``|u − input_offset| > max_abs_input``) in
        ``implausible_skips``. Either is rejected before any arithmetic and enters the
        regressor history as missing (NaN): no regressor mixes it with good samples, and
        estimation pauses until the history holds only good samples again.

        Parameters
        ----------
        y : float
            Output at ``t_k`` [rad].
        u : float
            Valve voltage applied over ``[t_{k-1}, t_k)`` [V, absolute].

        """
        u = u - self._input_offset
        if not (abs(y) <= self._max_output and abs(u) <= self._max_input):  # NaN fails too
            if math.isfinite(y) and math.isfinite(u):
                self._implausible_skips += 1
            else:
                self._skipped_nonfinite += 1
            y = y if abs(y) <= self._max_output else math.nan
            u = u if abs(u) <= self._max_input else math.nan
        y = y * self._scale
        self._u_lags.insert(0, u)
        self._u_lags.pop()
        if self._integrator:
            target = y - self._y_last
            self._y_last = y
        else:
            target = y
        regressor = [-v for v in self._y_lags] + self._u_lags[self._delay:]
        if self._with_offset:
            regressor.append(1.0)
        if self._na:
            self._y_lags.insert(0, target)
            self._y_lags.pop()
        total = target + sum(regressor)
        if not math.isfinite(total):
            return False
        return self._estimate(np.array(regressor), target)

    @property
    def model(self) -> ArxModel:
        """Return the current estimate as an :class:`ArxModel` (``σ² C`` and ``σ²`` included)."""
        if self._model_cache is None:
            na, nb = self._na, self._nb
            theta = self._theta
            offset = float(theta[-1]) if self._with_offset else self._template.offset
            self._model_cache = replace(
                self._template, a=tuple(theta[:na]), b=tuple(theta[na:na + nb]),
                offset=offset, covariance=self._covariance * self._noise_variance,
                noise_variance=self._noise_variance)
        return self._model_cache

    @property
    def theta(self) -> np.ndarray:
        """Return the parameter vector ``[a1.., b1.., (c)]`` in the model's output unit."""
        return self._theta.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Return the current covariance ``C``."""
        return self._covariance.copy()

    @property
    def diagnostics(self) -> EstimatorDiagnostics:
        """Counters and the forgetting state after the latest sample."""
        if self.config.forgetting == 'adaptive':
            forgetting = self._phi_f
        elif self.config.forgetting == 'fixed':
            forgetting = self.config.forgetting_factor
        else:
            forgetting = 1.0
        return EstimatorDiagnostics(
            prediction_error=self._error / self._scale, forgetting=forgetting,
            covariance_trace=float(np.trace(self._covariance)), lambda_=self._lambda,
            nu=self._nu, updates=self._updates, skipped_nonfinite=self._skipped_nonfinite,
            dead_zone_skips=self._dead_zone_skips, projections=self._projections,
            resets=self._resets, outlier_skips=self._outlier_skips,
            implausible_skips=self._implausible_skips)

    # -- one recursive step ----------------------------------------------------------------------
    def _estimate(self, phi: np.ndarray, target: float) -> bool:
        theta = self._theta
        covariance = self._covariance
        error = target - self._fixed_offset - float(theta @ phi)
        self._error = error
        if abs(error) <= self._dead_zone:
            self._dead_zone_skips += 1
            return False
        if not abs(error) <= self._max_error:
            self._outlier_skips += 1
            return False
        c_phi = covariance @ phi
        xi = float(phi @ c_phi)
        if not xi >= 0.0 or not math.isfinite(xi):
            return self._reset_to_good()
        if xi == 0.0:             # Φ carries nothing C can learn from: θ, C and φ stay (eq. 16)
            return False
        mode = self.config.forgetting
        if mode == 'adaptive':
            new_theta = theta + c_phi * (error / (1.0 + xi))             # eq. 13
            phi_f = self._phi_f                                          # φ_k, from step k-1
            epsilon = phi_f - (1.0 - phi_f) / xi                         # eq. 16
            gain = epsilon / (phi_f * (1.0 + xi))                        # 1/(1/ε + ξ), eq. 15
            covariance = covariance - gain * np.outer(c_phi, c_phi)
            self._lambda = phi_f * (self._lambda + error * error / (1.0 + xi))   # eq. 20
            nu = self._nu = phi_f * (self._nu + 1.0)                     # eq. 18
            eta = error * error / self._lambda                           # eq. 19
            self._phi_f = 1.0 / (1.0 + (1.0 + self.config.rho) * (       # eq. 17: φ_{k+1}
                math.log1p(xi) + ((nu + 1.0) * eta / (1.0 + xi + eta) - 1.0)
                * xi / (1.0 + xi)))
        else:
            lam = self.config.forgetting_factor if mode == 'fixed' else 1.0
            new_theta = theta + c_phi * (error / (lam + xi))             # eq. 11
            gain = 1.0 / (lam + xi)
            covariance = (covariance - gain * np.outer(c_phi, c_phi)) / lam   # eq. 12
        # The trace itself, not one carried from step to step: under fixed forgetting a
        # carried trace's rounding error grows by 1/λ a step (1e6 against a true 0.08 after
        # 5000 steps at λ = 0.98), and the cap then shrank the real C.
        trace = float(np.trace(covariance))
        if trace > self.config.max_covariance_trace:
            covariance = covariance * (self.config.max_covariance_trace / trace)
        if not (float(new_theta @ new_theta) < self._max_norm2
                and math.isfinite(trace)
                and math.isfinite(float(covariance.sum())) and self._phi_f > 0.0
                and math.isfinite(self._phi_f) and math.isfinite(self._lambda)):
            return self._reset_to_good()
        new_theta = self._project(theta, new_theta)
        self._theta = new_theta
        self._covariance = covariance
        self._good = (new_theta, covariance, self._phi_f, self._lambda, self._nu)
        self._updates += 1
        self._model_cache = None
        return True

    def _admissible(self, theta: np.ndarray) -> bool:
        na = self._na
        if self._gain_sign != 0.0 and not float(self._gain_mask @ theta) > 0.0:
            return False
        if self._check_poles:
            return roots_inside([1.0, *theta[:na]], self.config.max_pole_radius)
        return True

    def _project(self, old: np.ndarray, new: np.ndarray) -> np.ndarray:
        """Pull ``new`` back towards ``old`` (halving the step) until it is admissible."""
        if self._admissible(new):
            return new
        self._projections += 1
        step = new - old
        for _ in range(4):
            step = 0.5 * step
            candidate = old + step
            if self._admissible(candidate):
                return candidate
        return old

    def _reset_to_good(self) -> bool:
        self._theta, self._covariance, self._phi_f, self._lambda, self._nu = self._good
        self._resets += 1
        self._model_cache = None
        return False
