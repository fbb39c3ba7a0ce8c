"""What every control law shares: diagnostics, the valve's range and saturation."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ['ControllerDiagnostics', 'VALVE_MIN', 'VALVE_MAX', 'VALVE_CENTRE', 'LAW_CODES',
           'saturate']

#: FESTO MPYE-5 input range and closed centre [V].
VALVE_MIN = 0.0
VALVE_MAX = 10.0
VALVE_CENTRE = 5.0

#: Numeric code of each law on ``controller_diagnostics`` (msg_conventions.md).
LAW_CODES = {'mvc': 0, 'gpc': 1, 'pid': 2}


@dataclass
class ControllerDiagnostics:
    """What a law did at the latest sample (published on ``controller_diagnostics``)."""

    error: float            # r(t_k) - y(t_k) [rad]
    u_unsaturated: float    # the law's output before saturation [V]
    saturated: bool         # the output was clipped to the valve range
    fallback: bool          # MVC refused to cancel B and used its fallback law
    law: str                # the configured law: 'mvc', 'gpc' or 'pid'
    model_ready: bool = True   # False while a model-based law holds the centre for want of a model


def saturate(value: float, low: float = VALVE_MIN, high: float = VALVE_MAX) -> float:
    """``value`` clipped to ``[low, high]`` (a NaN becomes the centre between them)."""
    if value != value:
        return 0.5 * (low + high)
    return low if value < low else high if value > high else value
