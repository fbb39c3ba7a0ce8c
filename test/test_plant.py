"""Physics sanity of the PAM joint plant core (pam_sim.plant), no ROS."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pam_sim.disturbances import DisturbanceSchedule, LoadEvent, ParameterChange
from pam_sim.parameters import ConfigError
from pam_sim.plant import PamJointParams, PamJointPlant

BAR = 1e5


def run(plant: PamJointPlant, voltages) -> np.ndarray:
    """Step ``plant`` through ``voltages``; rows (t, θ_true, θ_meas, ω, P1, P2, load, effort)."""
    rows = []
    for u in voltages:
        m = plant.step(u)
        rows.append((m.time, m.true_position, m.position, m.true_velocity,
                     m.pressure_agonist, m.pressure_antagonist, m.load_torque, m.effort))
    return np.array(rows)


def test_centre_equilibrium_is_at_rest_near_2_5_bar_gauge():
    plant = PamJointPlant(PamJointParams(noise_std=0.0))
    first = plant.reset()
    gauge = plant.centre_pressure - plant.params.atmospheric_pressure
    assert 2.2 * BAR < gauge < 2.8 * BAR
    assert first.pressure_agonist == first.pressure_antagonist == plant.centre_pressure
    out = run(plant, [5.0] * 300)
    assert np.max(np.abs(out[:, 1])) < 1e-12
    assert np.max(np.abs(out[:, 3])) < 1e-12
    assert np.max(np.abs(out[:, 4:6] - plant.centre_pressure)) < 1e-6 * BAR
    assert np.all(out[:, 2] == 0.0)       # no noise: the encoder reads 0


@pytest.mark.parametrize('v', [0.03, 0.2, 1.0, 5.0])
def test_mirror_symmetry(v):
    params = PamJointParams(noise_std=0.0)
    up = run(PamJointPlant(params), [5.0 + v] * 150)
    down = run(PamJointPlant(params), [5.0 - v] * 150)
    np.testing.assert_allclose(up[:, 1], -down[:, 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(up[:, 4], down[:, 5], rtol=1e-9)
    assert np.max(np.abs(up[:, 1])) > math.radians(1.0)


def test_agonist_inflates_and_turns_joint_positive_above_5_volt():
    plant = PamJointPlant(PamJointParams(noise_std=0.0))
    out = run(plant, [5.3] * 30)
    assert out[-1, 1] > math.radians(5.0)
    assert out[-1, 4] > plant.centre_pressure > out[-1, 5]
    assert out[0, 7] > 0.0     # net muscle torque positive while it accelerates the joint


@pytest.mark.parametrize('changes, message', [
    ({'inertia': -0.03}, 'inertia must be > 0'),
    ({'inertia': 0.0}, 'inertia must be > 0'),
    ({'sample_time': 0.0}, 'sample_time must be >= 0.0001'),
    ({'sample_time': -0.01}, 'sample_time must be >= 0.0001'),
    ({'integration_steps': 0}, 'integration_steps must be >= 1'),
    ({'supply_pressure': 1.0e5}, 'supply_pressure must be >= 150000'),
    ({'supply_pressure': 1.6e5, 'atmospheric_pressure': 1.19e5}, None),
    ({'noise_std': float('nan')}, 'noise_std must be finite'),
    ({'valve_centre_voltage': 6.0}, 'must stay within the 0-10 V command range'),
    ({'linear_pressure_ratio': 0.9, 'critical_pressure_ratio': 0.9},
     'linear_pressure_ratio must be > critical_pressure_ratio'),
    ({'pre_contraction': 0.19, 'braid_angle': math.radians(40.0)},
     'pre_contraction must be < 0.1599'),
])
def test_invalid_params_refused_with_reason(changes, message):
    if message is None:
        PamJointParams(**changes)        # a valid corner: must not raise
        return
    with pytest.raises(ConfigError, match=message):
        PamJointParams(**changes)


def test_rk4_converges_at_high_order_when_the_step_is_halved():
    # A step in one direction (ω ≥ 0, no friction reversal): the right-hand side is smooth, so
    # halving the RK4 step should shrink the error about 16x (4th order); assert > 10x.
    def trajectory(steps, voltages):
        plant = PamJointPlant(PamJointParams(noise_std=0.0, integration_steps=steps))
        return np.array([plant.step(v).true_position for v in voltages])

    voltages = [5.2] * 100
    reference = trajectory(320, voltages)
    errors = [np.max(np.abs(trajectory(n, voltages) - reference)) for n in (2, 4, 8, 16)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 10.0), (errors, ratios)
    assert errors[2] < 1e-9                     # the default 10 sub-steps are well converged
    # With reversals (|ω| and the friction state are not smooth there) it still converges.
    sine = list(5.0 + 0.1 * np.sin(2 * np.pi * 0.5 * np.arange(200) * 0.01))
    reference = trajectory(320, sine)
    errors = [np.max(np.abs(trajectory(n, sine) - reference)) for n in (2, 4, 8, 16)]
    assert all(e_next < e / 2.0 for e, e_next in zip(errors, errors[1:])), errors


def test_bang_bang_input_keeps_state_finite_and_pressures_bounded():
    params = PamJointParams()
    rng = np.random.default_rng(7)
    # Random 0/10 V switching with dwell times of 2-50 samples, 20 s.
    voltages = []
    while len(voltages) < 2000:
        voltages += [float(rng.choice([0.0, 10.0]))] * int(rng.integers(2, 50))
    out = run(PamJointPlant(params), voltages[:2000])
    assert np.all(np.isfinite(out))
    # Between exhaust and supply, up to the small transient overshoot of a chamber compressed
    # by the joint's own motion (the valve then passes a reverse flow: physical, bounded).
    pressures = out[:, 4:6]
    print(f'bang-bang pressures {pressures.min() / BAR:.3f}..{pressures.max() / BAR:.3f} bar')
    assert pressures.min() >= params.atmospheric_pressure - 0.05 * BAR
    assert pressures.max() <= params.supply_pressure + 0.15 * BAR
    assert np.max(np.abs(out[:, 1])) < params.endstop_angle + math.radians(3.0)
    assert np.max(np.abs(out[:, 1])) > params.endstop_angle      # it did reach the stops


def test_end_stops_hold_near_60_degrees():
    params = PamJointParams(noise_std=0.0)
    for voltage, sign in ((10.0, 1.0), (0.0, -1.0)):
        out = run(PamJointPlant(params), [voltage] * 300)
        final = sign * math.degrees(out[-1, 1])
        assert 60.0 < final < 61.0
        assert np.max(sign * np.degrees(out[:, 1])) < 63.0      # first impact at full speed
        assert abs(out[-1, 3]) < 1e-3


def test_quasi_static_hysteresis_loop_width():
    # Hold +25 deg, come back to 5 V, hold -25 deg, back to 5 V (15 s each: the leak-limited
    # pressures settle): the two angles at 5 V differ by the braid-friction loop width,
    # 2 T_hyst / K ≈ 6.7 deg with DESIGN's figures (expected 5-9 deg).
    params = PamJointParams(noise_std=0.0)
    plant = PamJointPlant(params)
    hold = int(15.0 / params.sample_time)
    ends, peak = [], 0.0
    for offset in (0.03, 0.0, -0.03, 0.0):
        out = run(plant, [5.0 + offset] * hold)
        ends.append(math.degrees(out[-1, 1]))
        peak = max(peak, float(np.max(np.abs(np.degrees(out[:, 1])))))
    width = ends[1] - ends[3]
    print(f'quasi-static loop over +-{peak:.1f} deg: {width:.2f} deg wide')
    assert 23.0 < peak < 28.0
    assert 5.0 < width < 9.0
    # No friction, no loop.
    plant = PamJointPlant(dataclasses.replace(params, friction_force=0.0,
                                              friction_pressure_gain=0.0))
    ends = [math.degrees(run(plant, [5.0 + offset] * hold)[-1, 1]) for offset in (0.03, 0.0)]
    assert abs(ends[1]) < 0.1


def test_reproducible_by_seed():
    voltages = list(5.0 + 0.2 * np.sin(np.arange(300) * 0.05))
    first = run(PamJointPlant(PamJointParams(), seed=11), voltages)
    again = run(PamJointPlant(PamJointParams(), seed=11), voltages)
    other = run(PamJointPlant(PamJointParams(), seed=12), voltages)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first[:, 1], other[:, 1])       # same physics
    assert not np.array_equal(first[:, 2], other[:, 2])           # different noise
    plant = PamJointPlant(PamJointParams(), seed=11)
    run(plant, voltages)
    plant.reset()
    np.testing.assert_array_equal(run(plant, voltages), first)    # reset re-seeds
    # Measured = encoder-quantised true angle + noise of the configured size.
    params = PamJointParams()
    residual = first[:, 2] - first[:, 1]
    assert np.max(np.abs(residual)) < params.encoder_resolution / 2 + 5 * params.noise_std
    assert 0.5 * params.noise_std < np.std(residual) < 2.0 * params.noise_std


def test_encoder_quantisation_without_noise():
    for quadrature, quantum in ((False, 0.1), (True, 0.025)):
        params = PamJointParams(noise_std=0.0, encoder_quadrature=quadrature)
        out = run(PamJointPlant(params), [5.05] * 100)
        counts = np.degrees(out[:, 2]) / quantum
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
        assert np.max(np.abs(out[:, 2] - out[:, 1])) <= math.radians(quantum) / 2 + 1e-15


def test_load_step_pushes_the_joint_towards_negative_angle():
    schedule = DisturbanceSchedule(loads=(LoadEvent(time=0.5, torque=1.2),
                                          LoadEvent(time=2.0, torque=-0.6, ramp_time=0.5)))
    out = run(PamJointPlant(PamJointParams(noise_std=0.0), schedule), [5.0] * 300)
    t, theta, load = out[:, 0], out[:, 1], out[:, 6]
    assert np.all(theta[t <= 0.5] == 0.0)
    assert np.all(load[t < 0.5] == 0.0) and np.all(load[(t >= 0.5) & (t < 2.0)] == 1.2)
    np.testing.assert_allclose(load[t >= 2.5], 0.6)
    np.testing.assert_allclose(load[(t > 2.0) & (t < 2.5)],
                               1.2 - 0.6 * (t[(t > 2.0) & (t < 2.5)] - 2.0) / 0.5)
    assert theta[t == 1.0][0] < math.radians(-5.0)
    assert theta[-1] > theta[t == 2.0][0]            # the load halved: the joint comes back


def test_permanent_load_and_gravity_pull_the_joint_down():
    plant = PamJointPlant(PamJointParams(noise_std=0.0),
                          DisturbanceSchedule(permanent_load=0.3))
    assert run(plant, [5.0] * 100)[-1, 1] < math.radians(-1.0)
    plant = PamJointPlant(PamJointParams(noise_std=0.0, gravity_torque=1.0))
    plant.reset()
    assert run(plant, [5.0] * 100)[-1, 1] == 0.0     # upright: sin 0 = 0
    tilted = run(PamJointPlant(PamJointParams(noise_std=0.0, gravity_torque=1.0)), [5.1] * 50)
    free = run(PamJointPlant(PamJointParams(noise_std=0.0)), [5.1] * 50)
    assert tilted[-1, 1] < free[-1, 1]


def test_parameter_change_is_applied_at_its_time():
    params = PamJointParams(noise_std=0.0)
    schedule = DisturbanceSchedule(changes=(ParameterChange(1.0, 'inertia', 0.06),))
    voltages = list(5.0 + 0.1 * np.sign(np.sin(np.arange(300) * 0.03)))
    plant = PamJointPlant(params, schedule)
    changed = run(plant, voltages)
    same = run(PamJointPlant(params), voltages)
    t = changed[:, 0]
    np.testing.assert_array_equal(changed[t <= 1.0], same[t <= 1.0])
    assert np.max(np.abs(changed[t > 1.05, 1] - same[t > 1.05, 1])) > math.radians(0.1)
    assert plant.params.inertia == 0.06
    plant.reset()
    assert plant.params.inertia == 0.03


@pytest.mark.parametrize('change, message', [
    (ParameterChange(1.0, 'inertia', -1.0), 'inertia must be > 0'),
    (ParameterChange(1.0, 'mass', 1.0), "unknown or fixed plant parameter 'mass'"),
    (ParameterChange(1.0, 'sample_time', 0.02), "fixed plant parameter 'sample_time'"),
])
def test_bad_parameter_change_refused_at_construction(change, message):
    with pytest.raises(ConfigError, match=message):
        PamJointPlant(PamJointParams(), DisturbanceSchedule(changes=(change,)))


def test_saturation_and_nan_voltage():
    plant = PamJointPlant(PamJointParams())
    assert plant.step(12.0).applied_voltage == 10.0
    assert plant.step(-3.0).applied_voltage == 0.0
    assert plant.step(float('nan')).applied_voltage == 5.0


def test_near_centre_velocity_gain_in_design_range():
    # Mean angular velocity over the first 0.3 s after a small step from the centre.
    gains = []
    for dv in (0.05, -0.05, 0.1):
        out = run(PamJointPlant(PamJointParams(noise_std=0.0)), [5.0 + dv] * 30)
        gains.append(math.degrees(out[-1, 1]) / out[-1, 0] / dv)
    print('near-centre velocity gain [deg/s per V]:', np.round(gains, 1))
    assert all(150.0 < g < 500.0 for g in gains)


def ringing(**changes):
    """Frequency [Hz] and damping ratio of ω after a 10 ms, 0.5 N·m load pulse at the centre."""
    params = PamJointParams(noise_std=0.0, sample_time=0.001, integration_steps=1, **changes)
    schedule = DisturbanceSchedule(loads=(LoadEvent(0.0, 0.5, duration=0.01),))
    out = run(PamJointPlant(params, schedule), [5.0] * 2000)
    w = out[:, 3]
    crossings = np.where(np.sign(w[1:]) != np.sign(w[:-1]))[0][:7]
    frequency = 1.0 / (2.0 * np.mean(np.diff(crossings)) * params.sample_time)
    peaks = np.array([np.max(np.abs(w[i:j])) for i, j in zip(crossings, crossings[1:])])
    decrement = 2.0 * np.mean(np.log(peaks[:-1] / peaks[1:]))      # per full period
    return frequency, decrement / math.sqrt(4.0 * math.pi ** 2 + decrement ** 2)


def test_lightly_damped_mode_near_2_5_hz():
    # The muscle stiffness (elastic + pneumatic) against J: DESIGN's ≈ 2.5 Hz, ζ ≈ 0.17 mode,
    # seen cleanly once the braid is sliding (here: friction off). For sub-degree motion the
    # Dahl presliding stiffness T_hyst/δ adds to it and the mode moves up (printed).
    frequency, zeta = ringing(friction_force=0.0, friction_pressure_gain=0.0)
    presliding_frequency, presliding_zeta = ringing()
    print(f'mode: {frequency:.2f} Hz, zeta {zeta:.2f} (sliding); '
          f'{presliding_frequency:.2f} Hz, zeta {presliding_zeta:.2f} (presliding)')
    assert 2.0 < frequency < 3.0
    assert 0.1 < zeta < 0.3
    assert presliding_frequency > frequency


def test_prbs_least_squares_arx_fit_lands_near_the_papers_coefficients():
    # DESIGN: a 2nd-order LS fit of 20 s of PRBS (±0.2 V, 50 ms bits) at Ts = 10 ms lands near
    # the paper's numbers, a1 ≈ -1.92..-1.96, a2 ≈ 0.92..0.965, poles just inside z = 1, and a
    # zero of B far outside the unit circle. Measured here: a1 -1.960..-1.965,
    # a2 0.963..0.967 over seeds 0-2 (the edge of that range); asserted with a small margin.
    params = PamJointParams()
    bits = np.random.default_rng(0).choice([-0.2, 0.2], 400)
    u = np.repeat(bits, 5)
    plant = PamJointPlant(params, seed=0)
    y = np.array([plant.reset().position] + [plant.step(5.0 + v).position for v in u])
    k = np.arange(2, len(u))
    regressors = np.column_stack([-y[k - 1], -y[k - 2], u[k - 1], u[k - 2]])
    a1, a2, b1, b2 = np.linalg.lstsq(regressors, y[k], rcond=None)[0]
    poles = np.roots([1.0, a1, a2])
    print(f'LS ARX(2,2): a1 {a1:.4f} a2 {a2:.4f} b1 {b1:.3e} b2 {b2:.3e}, '
          f'|poles| {np.abs(poles).max():.4f}, zero {-b2 / b1:.2f}')
    assert -1.975 < a1 < -1.92
    assert 0.92 < a2 < 0.975
    assert 0.95 < np.abs(poles).max() < 1.0
    assert abs(b2 / b1) > 2.0
