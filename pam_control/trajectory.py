"""
Reference trajectories and PRBS valve excitation as pure functions of time (ROS-free).

Every shape is a function ``t -> (position, velocity)`` that accepts a float or an array, so the
preview of the future reference (``r(t0 + i·Ts)``, i = 0..H) is the function itself evaluated
ahead of time and is exact. Positions are in rad, velocities in rad/s (REP-103); the reference is
clipped to the joint's range ``[position_min, position_max]`` (velocity 0 where clipped).

Shapes (paper §7, Figures 10–15):

* ``ladder`` — ``offset`` plus one ``ladder_step_height`` at each of ``ladder_step_times`` (the
  paper's steps at t = 5, 10, 15 s: 0 → 10 → 20 → 30°).
* ``sine`` — ``offset + sine_amplitude·sin(2π·sine_frequency·t + sine_phase)``.
* ``step`` — ``offset``, then ``offset + step_height`` from ``step_time`` on.
* ``waypoints`` — linear interpolation through ``(waypoint_times[i], waypoint_positions[i])``,
  held before the first and after the last point.
* ``prbs`` — no position reference (the reference holds ``offset``); the valve is driven open
  loop by :class:`PrbsExcitation`, ``prbs_offset ± prbs_amplitude`` in bits of ``prbs_bit_time``
  from a maximal-length linear feedback shift register. The default, ±0.2 V in 60 ms bits, is
  what the project identifies with (40 s of it: ``params/scenarios/prbs_identification.yaml``,
  :func:`pam_control.core_loop.identify_integrator_model`); DESIGN.md's 50 ms bits excite the
  plant far better than one-sample bits, 60 ms bits add the low-frequency excitation that finds
  the ringing mode of a heavy, stiff-friction plant (docs/robustness.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from pam_sim.parameters import ConfigError, spec, validate

__all__ = ['TrajectoryError', 'TrajectoryConfig', 'Trajectory', 'PrbsExcitation', 'MODES',
           'LFSR_TAPS', 'check_config', 'make_trajectory', 'lfsr_sequence', 'preview_times']

MODES = ('ladder', 'sine', 'step', 'waypoints', 'prbs')

# Taps of maximal-length Fibonacci LFSRs (Xilinx XAPP052 table), register length -> taps.
LFSR_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 6, 4, 1), 13: (13, 4, 3, 1),
    14: (14, 5, 3, 1), 15: (15, 14), 16: (16, 15, 13, 4),
}

# Guard against t/bit_time landing a hair below an integer (0.05/0.05 computed as 0.999...).
_BIT_EPSILON = 1e-9

TimeLike = Union[float, np.ndarray]


class TrajectoryError(ConfigError):
    """A trajectory configuration is inconsistent (the message carries the bad value)."""


@dataclass(frozen=True)
class TrajectoryConfig:
    """Shape parameters of the reference trajectory and of the PRBS excitation."""

    mode: str = field(default='ladder', metadata=spec(
        '', 'trajectory shape', choices=MODES))
    offset: float = field(default=0.0, metadata=spec(
        'rad', 'base position: ladder start, sine centre, step start, reference in prbs mode',
        -math.pi, math.pi))
    ladder_step_times: tuple[float, ...] = field(default=(5.0, 10.0, 15.0), metadata=spec(
        's', 'times of the ladder steps (paper: 5, 10, 15 s), increasing', 0.0, 1e6))
    ladder_step_height: float = field(default=math.radians(10.0), metadata=spec(
        'rad', 'height of each ladder step (paper: 10 deg)', -math.pi, math.pi))
    sine_amplitude: float = field(default=math.radians(20.0), metadata=spec(
        'rad', 'sine amplitude', 0.0, math.pi))
    sine_frequency: float = field(default=0.5, metadata=spec(
        'Hz', 'sine frequency', 0.0, 50.0))
    sine_phase: float = field(default=0.0, metadata=spec(
        'rad', 'sine phase at t = 0', -2 * math.pi, 2 * math.pi))
    step_time: float = field(default=1.0, metadata=spec(
        's', 'time of the single step', 0.0, 1e6))
    step_height: float = field(default=math.radians(10.0), metadata=spec(
        'rad', 'height of the single step', -math.pi, math.pi))
    waypoint_times: tuple[float, ...] = field(default=(0.0, 5.0, 10.0), metadata=spec(
        's', 'waypoint times, strictly increasing', 0.0, 1e6))
    waypoint_positions: tuple[float, ...] = field(default=(0.0, math.radians(10.0), 0.0),
                                                  metadata=spec(
        'rad', 'waypoint positions, one per waypoint time', -math.pi, math.pi))
    position_min: float = field(default=-1.0, metadata=spec(
        'rad', 'lower limit of the reference (joint range; end stops near -60 deg)',
        -math.pi, math.pi))
    position_max: float = field(default=1.0, metadata=spec(
        'rad', 'upper limit of the reference (joint range; end stops near +60 deg)',
        -math.pi, math.pi))
    prbs_offset: float = field(default=5.0, metadata=spec(
        'V', 'PRBS centre voltage (5 V = valve closed centre)', 0.0, 10.0))
    prbs_amplitude: float = field(default=0.2, metadata=spec(
        'V', 'PRBS amplitude: the valve gets offset +- amplitude', 0.0, 5.0))
    prbs_bit_time: float = field(default=0.06, metadata=spec(
        's', 'PRBS bit duration', 1e-4, 10.0))
    prbs_register_length: int = field(default=10, metadata=spec(
        'bits', 'LFSR register length n (period 2^n - 1 bits)', 2, 16))
    prbs_seed: int = field(default=1, metadata=spec(
        '', 'PRBS seed: selects the initial LFSR state', 0, 2 ** 31 - 1))


def check_config(config: TrajectoryConfig) -> None:
    """Raise :class:`TrajectoryError` when ``config`` is out of range or inconsistent."""
    try:
        validate(config)
    except ConfigError as err:
        raise TrajectoryError(str(err)) from None
    if not config.position_min < config.position_max:
        raise TrajectoryError(
            f'position_min ({config.position_min}) must be < position_max '
            f'({config.position_max})')
    if np.any(np.diff(config.ladder_step_times) <= 0):
        raise TrajectoryError(
            f'ladder_step_times must be strictly increasing, got {list(config.ladder_step_times)}')
    if len(config.waypoint_times) != len(config.waypoint_positions):
        raise TrajectoryError(
            f'waypoint_times ({len(config.waypoint_times)}) and waypoint_positions '
            f'({len(config.waypoint_positions)}) must have the same length')
    if len(config.waypoint_times) < 1:
        raise TrajectoryError('waypoints need at least one point')
    if np.any(np.diff(config.waypoint_times) <= 0):
        raise TrajectoryError(
            f'waypoint_times must be strictly increasing, got {list(config.waypoint_times)}')


class Trajectory:
    """
    The reference ``r(t)`` and ``ṙ(t)`` of one configuration, clipped to the joint's range.

    Parameters
    ----------
    config : TrajectoryConfig
        Shape and limits; checked with :func:`check_config`.

    """

    def __init__(self, config: TrajectoryConfig) -> None:
        check_config(config)
        self.config = config

    def sample(self, t: TimeLike) -> tuple[np.ndarray, np.ndarray]:
        """Position [rad] and velocity [rad/s] at time(s) ``t`` [s] (arrays of ``t``'s shape)."""
        t = np.asarray(t, dtype=float)
        position, velocity = self._unclipped(t)
        low, high = self.config.position_min, self.config.position_max
        clipped = (position < low) | (position > high)
        return np.clip(position, low, high), np.where(clipped, 0.0, velocity)

    def position(self, t: TimeLike) -> np.ndarray:
        """Position [rad] at time(s) ``t`` [s]."""
        return self.sample(t)[0]

    def step_times(self) -> tuple[float, ...]:
        """Return the times [s] at which the reference jumps (for per-step metrics)."""
        c = self.config
        if c.mode == 'ladder':
            return tuple(c.ladder_step_times)
        if c.mode == 'step':
            return (c.step_time,)
        return ()

    def _unclipped(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        zeros = np.zeros_like(t)
        if c.mode == 'ladder':
            steps = np.searchsorted(np.asarray(c.ladder_step_times), t, side='right')
            return c.offset + c.ladder_step_height * steps, zeros
        if c.mode == 'sine':
            w = 2 * math.pi * c.sine_frequency
            phase = w * t + c.sine_phase
            return (c.offset + c.sine_amplitude * np.sin(phase),
                    c.sine_amplitude * w * np.cos(phase))
        if c.mode == 'step':
            return c.offset + np.where(t >= c.step_time, c.step_height, 0.0), zeros
        if c.mode == 'waypoints':
            times = np.asarray(c.waypoint_times)
            positions = np.asarray(c.waypoint_positions)
            position = np.interp(t, times, positions)
            if len(times) < 2:
                return position, zeros
            slopes = np.diff(positions) / np.diff(times)
            segment = np.searchsorted(times, t, side='right') - 1
            inside = (segment >= 0) & (segment < len(slopes))
            velocity = np.where(inside, slopes[np.clip(segment, 0, len(slopes) - 1)], 0.0)
            return position, velocity
        return c.offset + zeros, zeros


def lfsr_sequence(register_length: int, seed: int) -> np.ndarray:
    """
    One period (``2^n - 1`` bits, values 0/1) of a maximal-length Fibonacci LFSR.

    The initial register state is ``seed mod (2^n - 1) + 1`` (never the all-zero lock-up state),
    so every seed gives a cyclic shift of the same m-sequence.
    """
    taps = LFSR_TAPS.get(register_length)
    if taps is None:
        raise TrajectoryError(
            f'prbs_register_length must be one of {min(LFSR_TAPS)}..{max(LFSR_TAPS)}, '
            f'got {register_length!r}')
    period = 2 ** register_length - 1
    state = seed % period + 1
    bits = np.empty(period, dtype=np.int8)
    for i in range(period):
        bits[i] = state & 1
        feedback = 0
        for tap in taps:
            feedback ^= (state >> (register_length - tap)) & 1
        state = (state >> 1) | (feedback << (register_length - 1))
    return bits


class PrbsExcitation:
    """
    Open-loop PRBS valve voltage ``u(t) = prbs_offset ± prbs_amplitude`` [V].

    Bit ``k = floor(t / prbs_bit_time)`` (t ≥ 0) of the LFSR m-sequence, repeated with period
    ``2^n - 1`` bits; before t = 0 the valve holds ``prbs_offset``.
    """

    def __init__(self, config: TrajectoryConfig) -> None:
        check_config(config)
        self.config = config
        self.bits = lfsr_sequence(config.prbs_register_length, config.prbs_seed)

    def voltage(self, t: TimeLike) -> np.ndarray:
        """Valve voltage [V] at time(s) ``t`` [s], clipped to the valve's 0–10 V."""
        c = self.config
        t = np.asarray(t, dtype=float)
        index = np.floor(t / c.prbs_bit_time + _BIT_EPSILON).astype(np.int64)
        bit = self.bits[np.mod(index, len(self.bits))]
        level = np.where(bit > 0, c.prbs_amplitude, -c.prbs_amplitude)
        return np.clip(np.where(t >= 0, c.prbs_offset + level, c.prbs_offset), 0.0, 10.0)


def make_trajectory(config: TrajectoryConfig) -> Trajectory:
    """Make the :class:`Trajectory` of ``config`` (raises :class:`TrajectoryError` if invalid)."""
    return Trajectory(config)


def preview_times(t0: float, sample_time: float, horizon: int) -> np.ndarray:
    """Return the times ``t0 + i·Ts`` [s], i = 0..H, of a reference preview."""
    return t0 + sample_time * np.arange(horizon + 1)
