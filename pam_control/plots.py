"""PNG figures of closed-loop runs in the style of the paper's Figures 10–15 (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - the backend is chosen first
import numpy as np  # noqa: E402

__all__ = ['RunSeries', 'plot_run', 'plot_comparison', 'plot_holding']


class RunSeries:
    """
    The sampled signals of one run, in SI (rad, V, s).

    Attributes
    ----------
    time, reference, angle, voltage : numpy.ndarray
        ``t_k`` [s], ``r(t_k)`` [rad], ``y(t_k)`` [rad], voltage held over ``[t_k, t_k+1)`` [V].
    parameters : numpy.ndarray
        Estimated ARX coefficients per sample, shape ``(k, n)`` (``(0, 0)``: none).
    parameter_names : list of str
        Names of the columns of ``parameters`` (``a1, a2, b1, b2, ...``).
    load : numpy.ndarray
        External load torque per sample [N·m] (empty: not recorded).
    true_angle : numpy.ndarray
        The simulated joint's true angle per sample [rad] (``ground_truth/joint_states``;
        empty: not recorded, e.g. on a real joint).

    """

    def __init__(self, time: np.ndarray, reference: np.ndarray, angle: np.ndarray,
                 voltage: np.ndarray, parameters: np.ndarray | None = None,
                 parameter_names: Sequence[str] = (), load: np.ndarray | None = None,
                 true_angle: np.ndarray | None = None) -> None:
        self.time = np.asarray(time, dtype=float)
        self.reference = np.asarray(reference, dtype=float)
        self.angle = np.asarray(angle, dtype=float)
        self.voltage = np.asarray(voltage, dtype=float)
        self.parameters = (np.zeros((0, 0)) if parameters is None
                           else np.asarray(parameters, dtype=float))
        self.parameter_names = list(parameter_names)
        self.load = np.zeros(0) if load is None else np.asarray(load, dtype=float)
        self.true_angle = (np.zeros(0) if true_angle is None
                           else np.asarray(true_angle, dtype=float))


def _events(axis, events: Sequence[tuple[float, str]]) -> None:
    for time, _ in events:
        axis.axvline(time, color='tab:red', linewidth=0.8, linestyle=':', alpha=0.8)


def plot_run(series: RunSeries, path: Path | str, title: str,
             events: Sequence[tuple[float, str]] = ()) -> Path:
    """
    Write the panels of one run (angle, error, valve voltage, A and B estimates) as PNG.

    Angles are shown in degrees, the paper's unit; dotted red lines mark disturbance events.
    """
    path = Path(path)
    panels = 5 if series.parameters.size else 3
    figure, axes = plt.subplots(panels, 1, figsize=(8, 2.0 * panels), sharex=True)
    t = series.time
    axes[0].plot(t, np.degrees(series.reference), 'k--', linewidth=1.0, label='reference')
    axes[0].plot(t, np.degrees(series.angle), 'tab:blue', linewidth=1.0, label='joint angle')
    axes[0].set_ylabel('angle [deg]')
    axes[0].legend(loc='best', fontsize=8)
    axes[1].plot(t, np.degrees(series.angle - series.reference), 'tab:orange', linewidth=0.8)
    axes[1].set_ylabel('error [deg]')
    axes[2].plot(t, series.voltage, 'tab:green', linewidth=0.8)
    axes[2].set_ylabel('valve [V]')
    axes[2].set_ylim(-0.3, 10.3)
    if panels == 5:
        n = min(len(t), series.parameters.shape[0])
        for column, name in enumerate(series.parameter_names):
            axis = axes[3] if name.startswith('a') else axes[4]
            axis.plot(t[:n], series.parameters[:n, column], linewidth=0.9, label=name)
        axes[3].set_ylabel('A estimate')
        axes[4].set_ylabel('B estimate [rad/V]')
        for axis in axes[3:]:
            axis.legend(loc='best', fontsize=7, ncol=4)
    return _finish(figure, axes, events, title, path)


def _finish(figure, axes, events: Sequence[tuple[float, str]], title: str, path: Path) -> Path:
    """Grid, event markers, time label and title on every panel; save the PNG and close."""
    for axis in axes:
        axis.grid(True, alpha=0.3)
        _events(axis, events)
    axes[-1].set_xlabel('time [s]')
    axes[0].set_title(title, fontsize=10)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path


def plot_comparison(runs: Mapping[str, RunSeries], path: Path | str, title: str,
                    events: Sequence[tuple[float, str]] = ()) -> Path:
    """Overlay the angle and valve voltage of several laws on one scenario (PNG)."""
    path = Path(path)
    figure, axes = plt.subplots(3, 1, figsize=(8, 6.6), sharex=True)
    reference_drawn = False
    for label, series in runs.items():
        if not reference_drawn:
            axes[0].plot(series.time, np.degrees(series.reference), 'k--', linewidth=1.0,
                         label='reference')
            reference_drawn = True
        axes[0].plot(series.time, np.degrees(series.angle), linewidth=1.0, label=label)
        axes[1].plot(series.time, np.degrees(series.angle - series.reference), linewidth=0.8,
                     label=label)
        axes[2].plot(series.time, series.voltage, linewidth=0.7, label=label)
    axes[0].set_ylabel('angle [deg]')
    axes[1].set_ylabel('error [deg]')
    axes[2].set_ylabel('valve [V]')
    axes[2].set_ylim(-0.3, 10.3)
    axes[0].legend(loc='best', fontsize=8)
    return _finish(figure, axes, events, title, path)


def plot_holding(runs: Mapping[str, RunSeries], path: Path | str, title: str,
                 step_times: Sequence[float], window: float = 1.0) -> Path:
    """
    Error of the encoder's reading and of the true angle over the last ``window`` s of each step.

    One row per law, one column per step (the window before the next step, or the end): the
    reading moves in 0.1° counts plus noise, the true angle is what the joint did; the dotted
    band is ± half a count, the scale ± 0.25° (a law that does not hold runs off it). Every
    series needs its ``true_angle``.
    """
    path = Path(path)
    first = next(iter(runs.values()))
    ends = [*step_times[1:], first.time[-1] + (first.time[1] - first.time[0])]
    figure, axes = plt.subplots(len(runs), len(ends), figsize=(2.6 * len(ends), 2.1 * len(runs)),
                                sharey=True, squeeze=False)
    for row, (label, series) in enumerate(runs.items()):
        for column, end in enumerate(ends):
            axis = axes[row][column]
            inside = (series.time >= end - window) & (series.time < end)
            t = series.time[inside]
            axis.step(t, np.degrees(series.angle - series.reference)[inside], where='post',
                      color='tab:blue', linewidth=0.8, label='reading')
            axis.plot(t, np.degrees(series.true_angle - series.reference)[inside],
                      color='tab:orange', linewidth=1.0, label='true angle')
            for level in (-0.05, 0.05):
                axis.axhline(level, color='grey', linewidth=0.7, linestyle=':')
            axis.set_ylim(-0.25, 0.25)
            axis.grid(True, alpha=0.3)
            if row == 0:
                axis.set_title(f'before {end:g} s', fontsize=9)
            if column == 0:
                axis.set_ylabel(f'{label}\nerror [deg]')
            if row == len(runs) - 1:
                axis.set_xlabel('time [s]')
    axes[0][0].legend(loc='best', fontsize=7)
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path
