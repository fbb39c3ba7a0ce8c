"""
The simulated antagonistic PAM joint: valve, orifice flows, chambers, muscles, joint, encoder.

Signal chain (DESIGN.md "A plausible plant"), state ``x = (θ, ω, P1, P2, z)``:

* **Valve** (FESTO MPYE-5 5/3 proportional valve, 0–10 V, 5 V closed centre): spool position
  ``x_v = sat((u - 5)/5, ±1)``. Muscle 1 (the *agonist*) sees the supply through
  ``A_max·max(x_v, 0) + A_leak,in`` and the exhaust through ``A_max·max(-x_v, 0) + A_leak,out``;
  muscle 2 (the *antagonist*) the mirror image. So ``u > 5 V`` inflates the agonist, deflates the
  antagonist and turns the joint towards +θ.
* **Orifice mass flow** (ISO 6358 form): ``ṁ = A·p_u·ψ(p_d/p_u)/√(RT)``, choked (``ψ = ψ_c``)
  below the critical ratio ``b = 0.528``, ``ψ = ψ_c·√(1 - ((r - b)/(1 - b))²)`` above it, and
  falling linearly to 0 between ``r = 0.98`` and 1 so that the flow is Lipschitz in the pressures
  (the square-root law has an infinite slope at ``r = 1``, which makes a fixed-step RK4 ring).
* **Chambers** (polytropic, isothermal supply air): ``Ṗ = (n/V)(RT·ṁ - P·V̇)``, ``n = 1.2``,
  ``V = V_dead + V_muscle(ε)``.
* **Muscles** (Tondu & Lopez, "Modeling and control of McKibben artificial muscle robot
  actuators", IEEE Control Systems 20(2), 2000): ``F = π r0² p_gauge [a(1 - kε)² - b]``,
  ``a = 3/tan²α0``, ``b = 1/sin²α0``, FESTO MAS-10-N-220 figures (r0 = 5 mm, L0 = 0.22 m,
  α0 ≈ 20.4° for 630 N at 6 bar, k ≈ 1.54 for zero force at 25 % contraction). The muscle
  volume is the one that makes the model energy-consistent, ``dV/dL = -F/p_gauge``, i.e.
  ``V(ε) = π r0² L0 [1 + a(1 - (1 - kε)³)/(3k) - bε]``, so ``V̇ = π r0² R g(ε) ω``. Contractions
  ``ε1,2 = ε0 ± Rθ/L0`` around the pre-contraction ``ε0``.
* **Joint**: ``J θ̈ = R(F1 - F2) - b_v ω - T_hyst - T_g sin θ - T_load(t) - T_stop``, with
  braid friction proportional to pressure through a Dahl/Bouc–Wen state
  ``ż = (ω - |ω| z)/δ``, ``T_hyst = R[2 f0 + h π r0² (p_g1 + p_g2)] z``, and soft end stops
  (a one-sided Hunt–Crossley contact ``T = δ(k + cω)`` beyond ±``endstop_angle``, which pushes
  only and is continuous at first contact).
* **Encoder**: ``pulses`` per revolution (×4 with quadrature) quantisation by rounding, plus
  seeded Gaussian noise.

The valve voltage is held over one sample period ``Ts``; a fixed-step RK4 with
``integration_steps`` sub-steps (default 10, i.e. 1 kHz at Ts = 10 ms) integrates it. The plant
starts at rest at the centre equilibrium (5 V, θ = 0, both chambers at the pressure where the
centre leaks balance: ≈ 3.5 bar absolute, i.e. ≈ 2.5 bar gauge, with the default 6 bar absolute
supply).

The inner loop is plain scalar Python: constants are unpacked into locals once per sample
period, the valve areas (constant over the period) are computed once, and the right-hand side is
a nested function over floats with the common choked-flow cases inlined.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pam_sim.disturbances import DisturbanceSchedule
from pam_sim.parameters import ConfigError, check_value, spec, validate

__all__ = ['PamJointParams', 'Measurement', 'PamJointPlant', 'orifice_flow_function']

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class PamJointParams:
    """
    Every physical and numerical constant of the simulated PAM joint (SI units).

    Starting figures are DESIGN.md's "A plausible plant"; each field's metadata gives its unit,
    source or reason, and valid range. Invalid values raise :class:`ConfigError`.
    """

    # -- timing ---------------------------------------------------------------------------
    sample_time: float = field(default=0.01, metadata=spec(
        's', 'sample period Ts; the valve voltage is held over it (DESIGN: 10 ms puts a '
        'least-squares ARX(2,2) fit where the paper\'s coefficients are)', 1e-4, 1.0))
    integration_steps: int = field(default=10, metadata=spec(
        '', 'fixed RK4 sub-steps per sample period (10 at Ts = 10 ms = 1 kHz, stable with the '
        'Lipschitz orifice law)', 1, 10000))
    # -- valve (FESTO MPYE-5) -------------------------------------------------------------
    valve_centre_voltage: float = field(default=5.0, metadata=spec(
        'V', 'valve voltage of the closed centre (FESTO MPYE-5: 5 V of 0-10 V)', 0.0, 10.0))
    valve_half_range: float = field(default=5.0, metadata=spec(
        'V', 'voltage from the centre to full spool travel; the applied voltage saturates to '
        'centre ± this (MPYE-5: 0-10 V)', 0.1, 10.0))
    valve_area: float = field(default=6e-6, metadata=spec(
        'm^2', 'effective C_d*A_max at full spool travel (DESIGN: 700 l/min valve in series '
        'with tubing)', 1e-8, 1e-4))
    leak_area_supply: float = field(default=0.7e-7, metadata=spec(
        'm^2', 'centre leak area supply->muscle (DESIGN: with the exhaust leak it holds both '
        'muscles near 2.5 bar gauge at 5 V)', 0.0, 1e-5))
    leak_area_exhaust: float = field(default=1.16e-7, metadata=spec(
        'm^2', 'centre leak area muscle->exhaust (DESIGN)', 1e-10, 1e-5))
    # -- air and orifice (ISO 6358) -------------------------------------------------------
    supply_pressure: float = field(default=6.0e5, metadata=spec(
        'Pa', 'absolute supply pressure (6 bar abs = 5 bar gauge: the muscles\' 5.7 N*m '
        'torque of DESIGN\'s load figures; DESIGN also tries 4-6 bar)', 1.5e5, 1.2e6))
    atmospheric_pressure: float = field(default=1.01325e5, metadata=spec(
        'Pa', 'absolute exhaust (ambient) pressure, standard atmosphere', 5e4, 1.2e5))
    critical_pressure_ratio: float = field(default=0.528, metadata=spec(
        '', 'ISO 6358 critical pressure ratio b (0.528: ideal nozzle, air)', 0.05, 0.9))
    linear_pressure_ratio: float = field(default=0.98, metadata=spec(
        '', 'above this pressure ratio psi falls linearly to 0 so the flow is Lipschitz '
        '(DESIGN: RK4 stability)', 0.9, 0.9999))
    heat_capacity_ratio: float = field(default=1.4, metadata=spec(
        '', 'gamma of air; sets the choked flow function psi_c (0.685 for 1.4)', 1.1, 1.67))
    polytropic_index: float = field(default=1.2, metadata=spec(
        '', 'polytropic exponent n of the chamber (DESIGN: 1.2, between isothermal 1 and '
        'adiabatic 1.4)', 1.0, 1.67))
    gas_constant: float = field(default=287.0, metadata=spec(
        'J/(kg*K)', 'specific gas constant of air', 100.0, 5000.0))
    temperature: float = field(default=293.0, metadata=spec(
        'K', 'air temperature, supply and chambers (DESIGN: 293 K)', 200.0, 400.0))
    dead_volume: float = field(default=12e-6, metadata=spec(
        'm^3', 'tubing and fitting volume per muscle (DESIGN: about 12 cm^3)', 1e-7, 1e-3))
    # -- muscles (Tondu-Lopez, FESTO MAS-10-N-220) ----------------------------------------
    muscle_radius: float = field(default=5e-3, metadata=spec(
        'm', 'rest radius r0 (MAS-10: 10 mm inner diameter)', 1e-3, 0.05))
    muscle_length: float = field(default=0.22, metadata=spec(
        'm', 'rest length L0 (MAS-10-N-220: 220 mm)', 0.02, 2.0))
    braid_angle: float = field(default=20.4 * _DEG, metadata=spec(
        'rad', 'initial braid angle alpha0 (20.4 deg: 630 N at 6 bar gauge, MAS-10 data)',
        5 * _DEG, 50 * _DEG))
    braid_correction: float = field(default=1.54, metadata=spec(
        '', 'Tondu-Lopez k (1.54: zero force at 25 % contraction, MAS-10 data)', 1.0, 3.0))
    pre_contraction: float = field(default=0.10, metadata=spec(
        '', 'contraction eps0 of both muscles at theta = 0 (DESIGN)', 0.0, 0.2))
    # -- joint ------------------------------------------------------------------------------
    pulley_radius: float = field(default=0.02, metadata=spec(
        'm', 'pulley radius R (DESIGN: 20 mm)', 1e-3, 0.2))
    inertia: float = field(default=0.03, metadata=spec(
        'kg*m^2', 'joint inertia J with the arm (DESIGN: gives the 2.5 Hz mode)', 0.0, 10.0,
        exclusive_minimum=True))
    viscous_damping: float = field(default=0.15, metadata=spec(
        'N*m*s/rad', 'viscous damping b_v (DESIGN: zeta about 0.17 on the 2.5 Hz mode)',
        0.0, 100.0))
    gravity_torque: float = field(default=0.0, metadata=spec(
        'N*m', 'm*g*l of the arm: gravity torque at theta = 90 deg (0: horizontal joint, '
        'gravity off by default)', -100.0, 100.0))
    endstop_angle: float = field(default=60 * _DEG, metadata=spec(
        'rad', 'soft end stops at +- this angle (DESIGN: near +-60 deg)', 5 * _DEG, 90 * _DEG))
    endstop_stiffness: float = field(default=1000.0, metadata=spec(
        'N*m/rad', 'end-stop spring (holds the full 5.7 N*m muscle torque within 0.4 deg)',
        1.0, 1e5))
    endstop_damping: float = field(default=300.0, metadata=spec(
        'N*m*s/rad^2', 'Hunt-Crossley end-stop damping c: T = d*(k + c*omega), pushing only, '
        'so the contact force is continuous (zeta about 0.5 at 1 deg penetration)', 0.0, 1e5))
    # -- braid friction / hysteresis (Dahl / Bouc-Wen) --------------------------------------
    friction_force: float = field(default=1.0, metadata=spec(
        'N', 'pressure-independent braid friction f0 per muscle (DESIGN: about 1 N)',
        0.0, 1000.0))
    friction_pressure_gain: float = field(default=0.25, metadata=spec(
        '', 'friction per unit of pressure force h (DESIGN: 0.25, about a 7 deg loop over '
        '+-25 deg)', 0.0, 5.0))
    hysteresis_width: float = field(default=0.5 * _DEG, metadata=spec(
        'rad', 'Dahl presliding displacement delta (DESIGN: 0.5 deg)', 1e-3 * _DEG, 20 * _DEG))
    # -- encoder and noise ----------------------------------------------------------------
    encoder_pulses: int = field(default=3600, metadata=spec(
        'pulses/rev', 'encoder lines per revolution (DESIGN: 3600 = 0.1 deg single edge)',
        1, 10_000_000))
    encoder_quadrature: bool = field(default=False, metadata=spec(
        '', 'count all four quadrature edges (0.025 deg at 3600 pulses)'))
    noise_std: float = field(default=0.02 * _DEG, metadata=spec(
        'rad', 'standard deviation of Gaussian noise added to the quantised angle (DESIGN: '
        '0.02 deg in the closed-loop trials)', 0.0, 0.1))

    def __post_init__(self) -> None:
        validate(self)
        if not self.linear_pressure_ratio > self.critical_pressure_ratio:
            raise ConfigError(f'linear_pressure_ratio must be > critical_pressure_ratio '
                              f'({self.critical_pressure_ratio}), got '
                              f'{self.linear_pressure_ratio!r}')
        if not (0.0 <= self.valve_centre_voltage - self.valve_half_range
                and self.valve_centre_voltage + self.valve_half_range <= 10.0):
            raise ConfigError(f'valve_centre_voltage ± valve_half_range must stay within the '
                              f'0-10 V command range, got {self.valve_centre_voltage!r} ± '
                              f'{self.valve_half_range!r}')
        if not self.supply_pressure > self.atmospheric_pressure:
            raise ConfigError(f'supply_pressure must be > atmospheric_pressure '
                              f'({self.atmospheric_pressure} Pa), got {self.supply_pressure!r}')
        if not self.pre_contraction < self.zero_force_contraction:
            raise ConfigError(f'pre_contraction must be < {self.zero_force_contraction:.4f} '
                              f'(the contraction where the muscle force vanishes for this '
                              f'braid), got {self.pre_contraction!r}')

    @property
    def tondu_a(self) -> float:
        """Tondu–Lopez ``a = 3/tan²α0``."""
        return 3.0 / math.tan(self.braid_angle) ** 2

    @property
    def tondu_b(self) -> float:
        """Tondu–Lopez ``b = 1/sin²α0``."""
        return 1.0 / math.sin(self.braid_angle) ** 2

    @property
    def zero_force_contraction(self) -> float:
        """Contraction where ``a(1 - kε)² = b`` (the force vanishes) [-]."""
        return (1.0 - math.sqrt(self.tondu_b / self.tondu_a)) / self.braid_correction

    @property
    def encoder_resolution(self) -> float:
        """Angle of one encoder count [rad]."""
        return 2.0 * math.pi / (self.encoder_pulses * (4 if self.encoder_quadrature else 1))

    @property
    def choked_flow_function(self) -> float:
        """``ψ_c = √(γ (2/(γ+1))^((γ+1)/(γ-1)))`` (0.685 for air)."""
        g = self.heat_capacity_ratio
        return math.sqrt(g * (2.0 / (g + 1.0)) ** ((g + 1.0) / (g - 1.0)))

    def numeric_field_names(self) -> tuple[str, ...]:
        """Fields a :class:`~pam_sim.disturbances.ParameterChange` may set during a run."""
        return tuple(f.name for f in dataclasses.fields(self)
                     if f.name not in _FIXED_DURING_RUN
                     and isinstance(getattr(self, f.name), (int, float))
                     and not isinstance(getattr(self, f.name), bool))


# Changing these mid-run would change the sampling the rest of the loop relies on.
_FIXED_DURING_RUN = frozenset({'sample_time', 'integration_steps'})


@dataclass(frozen=True)
class Measurement:
    """
    What the joint reports at the end of a sample period (see ``msg_conventions.md``).

    ``velocity`` is the backward difference of the reported (quantised, noisy) angle over one
    period, as an encoder driver computes it; 0 at reset. ``true_position`` and
    ``true_velocity`` are the model's state, for tests and metrics only.
    """

    time: float
    position: float
    velocity: float
    effort: float
    pressure_agonist: float
    pressure_antagonist: float
    applied_voltage: float
    load_torque: float
    true_position: float
    true_velocity: float = 0.0


def orifice_flow_function(critical_ratio: float, linear_ratio: float,
                          choked_psi: float) -> Callable[[float, float], float]:
    """
    Return ``flow(p_up, p_down) = p_up·ψ(p_down/p_up)`` [Pa], signed (negative = reverse).

    ISO 6358 form (choked below ``critical_ratio``, elliptic above it), with ψ falling linearly
    to 0 between ``linear_ratio`` and 1 (DESIGN.md). Mass flow = area·flow/√(RT).
    """
    b = critical_ratio
    inv_1b = 1.0 / (1.0 - b)
    t_lin = (linear_ratio - b) * inv_1b
    slope = choked_psi * math.sqrt(1.0 - t_lin * t_lin) / (1.0 - linear_ratio)
    sqrt = math.sqrt

    def flow(p_up: float, p_down: float) -> float:
        sign = 1.0
        if p_down > p_up:
            p_up, p_down, sign = p_down, p_up, -1.0
        if p_down <= b * p_up:
            return sign * choked_psi * p_up
        ratio = p_down / p_up
        if ratio <= linear_ratio:
            t = (ratio - b) * inv_1b
            return sign * choked_psi * p_up * sqrt(1.0 - t * t)
        return sign * slope * (p_up - p_down)

    return flow


class PamJointPlant:
    """
    The simulated PAM joint; ``step(u)`` holds ``u`` [V] for one period and measures.

    Parameters
    ----------
    params : PamJointParams
        Physical and numerical constants.
    schedule : DisturbanceSchedule, optional
        Load torques and parameter changes over time. Parameter changes are checked against
        ``params`` here (unknown or out-of-range → :class:`ConfigError`).
    seed : int
        Seed of the measurement-noise generator (``numpy.random.default_rng``).

    """

    def __init__(self, params: PamJointParams, schedule: DisturbanceSchedule | None = None,
                 seed: int = 0) -> None:
        self._initial_params = params
        self.schedule = schedule if schedule is not None else DisturbanceSchedule()
        self.seed = int(seed)
        self._check_changes(params, self.schedule)
        self.sample_time = params.sample_time
        self.reset()

    @staticmethod
    def _check_changes(params: PamJointParams, schedule: DisturbanceSchedule) -> None:
        allowed = params.numeric_field_names()
        metas = {f.name: f.metadata for f in dataclasses.fields(params)}
        for change in schedule.changes:
            if change.name not in allowed:
                raise ConfigError(f'parameter change names unknown or fixed plant parameter '
                                  f'{change.name!r}; allowed: {", ".join(allowed)}')
            reason = check_value(change.name, change.value, metas[change.name])
            if reason:
                raise ConfigError(f'parameter change at {change.time} s: {reason}')
            if isinstance(getattr(params, change.name), int) and change.value != int(change.value):
                raise ConfigError(f'parameter change at {change.time} s: {change.name} must be '
                                  f'an integer, got {change.value!r}')

    # -- public API -------------------------------------------------------------------------
    @property
    def params(self) -> PamJointParams:
        """Return the parameters in force now (after any scheduled change)."""
        return self._params

    @property
    def state(self) -> tuple[float, float, float, float, float]:
        """``(θ [rad], ω [rad/s], P1 [Pa abs], P2 [Pa abs], z [-])``."""
        return (self._theta, self._omega, self._p1, self._p2, self._z)

    @property
    def centre_pressure(self) -> float:
        """Absolute pressure of both chambers at rest at the valve centre [Pa]."""
        return self._centre_pressure

    def reset(self) -> Measurement:
        """Back to t = 0 at rest at the centre equilibrium; re-seed the noise; measure."""
        self._params = self._initial_params
        self._compile(self._params)
        self._rng = np.random.default_rng(self.seed)
        self._step_count = 0
        self.time = 0.0
        self._next_change = 0
        self._theta, self._omega, self._z = 0.0, 0.0, 0.0
        self._p1 = self._p2 = self._centre_pressure
        self._voltage = self._params.valve_centre_voltage
        self._last_position: float | None = None
        self._apply_changes()
        return self._measure()

    def step(self, valve_voltage: float) -> Measurement:
        """
        Hold ``valve_voltage`` [V] (saturated to the valve range) over one period.

        A NaN voltage is held as the closed centre. Returns the measurement at the period's
        end.
        """
        self._apply_changes()
        u = float(valve_voltage)
        centre, half = self._u_centre, self._u_half
        if u != u:
            u = centre
        u = min(max(u, centre - half), centre + half)
        self._voltage = u
        self._integrate((u - centre) / half)
        self._step_count += 1
        self.time = self._step_count * self.sample_time
        return self._measure()

    # -- internals --------------------------------------------------------------------------
    def _apply_changes(self) -> None:
        changes = self.schedule.changes
        tolerance = 1e-9 * self.sample_time
        changed = False
        while (self._next_change < len(changes)
               and changes[self._next_change].time <= self.time + tolerance):
            change = changes[self._next_change]
            value = change.value
            if isinstance(getattr(self._params, change.name), int):
                value = int(value)
            self._params = dataclasses.replace(self._params, **{change.name: value})
            self._next_change += 1
            changed = True
        if changed:
            self._compile(self._params)

    def _compile(self, p: PamJointParams) -> None:
        """Precompute every constant of the right-hand side into one tuple."""
        area0 = math.pi * p.muscle_radius ** 2
        a, b, k, eps0 = p.tondu_a, p.tondu_b, p.braid_correction, p.pre_contraction
        c = p.pulley_radius / p.muscle_length          # dε/dθ
        s0 = 1.0 - k * eps0
        # g(ε0 ± cθ) = a(1 - kε)² - b = G0 ± G1 θ + G2 θ²
        g0, g1, g2 = a * s0 * s0 - b, -2.0 * a * s0 * k * c, a * k * k * c * c
        # V(ε0 ± cθ) = Vc ± π r0² R (G0 θ ± G1 θ²/2 + G2 θ³/3)
        v_muscle0 = area0 * p.muscle_length * (
            1.0 + a * (1.0 - s0 ** 3) / (3.0 * k) - b * eps0)
        vr = area0 * p.pulley_radius
        psi_c = p.choked_flow_function
        flow = orifice_flow_function(p.critical_pressure_ratio, p.linear_pressure_ratio, psi_c)
        self._flow = flow
        self._u_centre, self._u_half = p.valve_centre_voltage, p.valve_half_range
        self._quantum = p.encoder_resolution
        self._noise_std = p.noise_std
        self._area0, self._gcoef = area0, (g0, g1, g2)
        self._centre_pressure = self._solve_centre_pressure(p, flow)
        self._const = (
            p.integration_steps, p.sample_time / p.integration_steps,
            p.valve_area, p.leak_area_supply, p.leak_area_exhaust,
            p.supply_pressure, p.atmospheric_pressure,
            p.critical_pressure_ratio * p.supply_pressure,          # choked supply limit
            p.linear_pressure_ratio * p.supply_pressure,            # end of the elliptic law
            p.atmospheric_pressure / p.critical_pressure_ratio,     # choked exhaust limit
            psi_c, psi_c * p.supply_pressure,
            math.sqrt(p.gas_constant * p.temperature), p.polytropic_index,
            p.dead_volume + v_muscle0, vr * g0, vr * g1 / 2.0, vr * g2 / 3.0, vr,
            g0, g1, g2,
            p.pulley_radius * area0,                                 # torque per Pa·g
            2.0 * p.pulley_radius * p.friction_force,
            p.pulley_radius * p.friction_pressure_gain * area0,
            1.0 / p.hysteresis_width, p.viscous_damping, 1.0 / p.inertia, p.gravity_torque,
            p.endstop_angle, p.endstop_stiffness, p.endstop_damping,
        )

    @staticmethod
    def _solve_centre_pressure(p: PamJointParams, flow: Callable[[float, float], float]) -> float:
        """Pressure where the centre leaks balance, ``A_in f(Ps, P) = A_out f(P, Pa)``."""
        low, high = p.atmospheric_pressure, p.supply_pressure
        for _ in range(200):
            mid = 0.5 * (low + high)
            net = (p.leak_area_supply * flow(p.supply_pressure, mid)
                   - p.leak_area_exhaust * flow(mid, p.atmospheric_pressure))
            if net > 0.0:
                low = mid
            else:
                high = mid
        return 0.5 * (low + high)

    def _load_function(self) -> Callable[[float], float] | None:
        return self.schedule.load_torque if self.schedule.has_loads else None

    def _integrate(self, spool: float) -> None:
        """Advance the state by one sample period with the spool at ``spool`` ∈ [-1, 1]."""
        (n_steps, h, a_valve, leak_in, leak_out, ps, pa, ps_choked, ps_linear, pa_choked, psi_c,
         m_supply_choked, srt, npoly, vc, v1c, v2c, v3c, vr, g0, g1c, g2c, torque_gain,
         fric0, fric_p, inv_delta, bv, inv_j, tgrav, stop, k_stop, d_stop) = self._const
        flow = self._flow
        opening = a_valve * spool
        if opening >= 0.0:
            ai1, ae1, ai2, ae2 = opening + leak_in, leak_out, leak_in, opening + leak_out
        else:
            ai1, ae1, ai2, ae2 = leak_in, leak_out - opening, leak_in - opening, leak_out
        ai1 *= srt
        ae1 *= srt
        ai2 *= srt
        ae2 *= srt
        sin, sqrt = math.sin, math.sqrt
        # subsonic supply flow: t = (P/Ps - b)/(1 - b) = P*t_scale - t_shift
        b_crit = ps_choked / ps
        t_scale, t_shift = 1.0 / (ps * (1.0 - b_crit)), b_crit / (1.0 - b_crit)

        def rhs(th: float, w: float, p1: float, p2: float, z: float,
                tl: float) -> tuple[float, float, float, float]:
            g1 = g0 + th * (g1c + th * g2c)
            g2 = g0 - th * (g1c - th * g2c)
            if g1 < 0.0:
                g1 = 0.0
            if g2 < 0.0:
                g2 = 0.0
            q1 = p1 - pa
            q2 = p2 - pa
            torque = torque_gain * (q1 * g1 - q2 * g2) - (fric0 + fric_p * (q1 + q2)) * z \
                - bv * w - tl
            if tgrav:
                torque -= tgrav * sin(th)
            if th > stop:
                t_stop = (th - stop) * (k_stop + d_stop * w)
                if t_stop > 0.0:
                    torque -= t_stop
            elif th < -stop:
                t_stop = (th + stop) * (k_stop - d_stop * w)
                if t_stop < 0.0:
                    torque -= t_stop
            if p1 <= ps_choked:
                m_in1 = m_supply_choked
            elif p1 <= ps_linear:
                t = p1 * t_scale - t_shift
                m_in1 = m_supply_choked * sqrt(1.0 - t * t)
            else:
                m_in1 = flow(ps, p1)
            if p2 <= ps_choked:
                m_in2 = m_supply_choked
            elif p2 <= ps_linear:
                t = p2 * t_scale - t_shift
                m_in2 = m_supply_choked * sqrt(1.0 - t * t)
            else:
                m_in2 = flow(ps, p2)
            m_out1 = psi_c * p1 if p1 >= pa_choked else flow(p1, pa)
            m_out2 = psi_c * p2 if p2 >= pa_choked else flow(p2, pa)
            v1 = vc + th * (v1c + th * (v2c + th * v3c))
            v2 = vc - th * (v1c - th * (v2c - th * v3c))
            vrw = vr * w
            dp1 = npoly * (ai1 * m_in1 - ae1 * m_out1 - p1 * vrw * g1) / v1
            dp2 = npoly * (ai2 * m_in2 - ae2 * m_out2 + p2 * vrw * g2) / v2
            dz = (w - (w if w >= 0.0 else -w) * z) * inv_delta
            return torque * inv_j, dp1, dp2, dz

        load = self._load_function()
        tl = self.schedule.permanent_load
        t0 = self._step_count * self.sample_time
        th, w, p1, p2, z = self._theta, self._omega, self._p1, self._p2, self._z
        half = 0.5 * h
        sixth = h / 6.0
        for i in range(n_steps):
            if load is not None:
                tl = load(t0 + (i + 0.5) * h)
            a1, b1, c1, d1 = rhs(th, w, p1, p2, z, tl)
            w2 = w + half * a1
            a2, b2, c2, d2 = rhs(th + half * w, w2, p1 + half * b1, p2 + half * c1,
                                 z + half * d1, tl)
            w3 = w + half * a2
            a3, b3, c3, d3 = rhs(th + half * w2, w3, p1 + half * b2, p2 + half * c2,
                                 z + half * d2, tl)
            w4 = w + h * a3
            a4, b4, c4, d4 = rhs(th + h * w3, w4, p1 + h * b3, p2 + h * c3, z + h * d3, tl)
            th += sixth * (w + 2.0 * (w2 + w3) + w4)
            w += sixth * (a1 + 2.0 * (a2 + a3) + a4)
            p1 += sixth * (b1 + 2.0 * (b2 + b3) + b4)
            p2 += sixth * (c1 + 2.0 * (c2 + c3) + c4)
            z += sixth * (d1 + 2.0 * (d2 + d3) + d4)
            if z > 1.0:
                z = 1.0
            elif z < -1.0:
                z = -1.0
        self._theta, self._omega, self._p1, self._p2, self._z = th, w, p1, p2, z

    def muscle_torque(self) -> float:
        """Net muscle torque ``R(F1 - F2)`` at the current state [N·m]."""
        g0, g1c, g2c = self._gcoef
        th = self._theta
        g1 = max(g0 + th * (g1c + th * g2c), 0.0)
        g2 = max(g0 - th * (g1c - th * g2c), 0.0)
        pa = self._params.atmospheric_pressure
        return self._params.pulley_radius * self._area0 * (
            (self._p1 - pa) * g1 - (self._p2 - pa) * g2)

    def _measure(self) -> Measurement:
        quantum = self._quantum
        position = round(self._theta / quantum) * quantum
        if self._noise_std > 0.0:
            position += self._noise_std * float(self._rng.standard_normal())
        velocity = 0.0 if self._last_position is None else \
            (position - self._last_position) / self.sample_time
        self._last_position = position
        load = self.schedule.load_torque(self.time)
        return Measurement(time=self.time, position=position, velocity=velocity,
                           effort=self.muscle_torque(), pressure_agonist=self._p1,
                           pressure_antagonist=self._p2, applied_voltage=self._voltage,
                           load_torque=load, true_position=self._theta,
                           true_velocity=self._omega)
