"""The control-law interface, its configurations and the factory ``make_law``."""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np

from pam_control.gpc import GpcConfig, GpcLaw
from pam_control.law_common import LAW_CODES, ControllerDiagnostics
from pam_control.mvc import MvcConfig, MvcLaw
from pam_control.pid import PidConfig, PidLaw
from pam_identify.arx import ArxModel
from pam_sim.parameters import ConfigError, from_mapping, validate

__all__ = ['ControlLaw', 'ControllerDiagnostics', 'LAW_CODES', 'LAW_NAMES', 'CONFIG_TYPES',
           'MvcConfig', 'GpcConfig', 'PidConfig', 'make_law', 'UnknownLawError']

#: The laws :func:`make_law` builds, the default self-tuning law first after the paper's.
LAW_NAMES = ('mvc', 'gpc', 'pid')

#: The configuration dataclass of each law (declare them with ``declare_config``).
CONFIG_TYPES: dict[str, type] = {'mvc': MvcConfig, 'gpc': GpcConfig, 'pid': PidConfig}


class UnknownLawError(ValueError):
    """A law name that :func:`make_law` does not know."""

    def __init__(self, name: str) -> None:
        super().__init__(f'unknown control law {name!r}; choose one of {", ".join(LAW_NAMES)}')
        self.name = name


@runtime_checkable
class ControlLaw(Protocol):
    """What the controller node calls once per sample."""

    name: str
    diagnostics: ControllerDiagnostics

    def compute(self, y: float, reference: np.ndarray, model: ArxModel | None) -> float:
        """
        Valve voltage in [0, 10] V for the angle ``y`` at ``t_k`` [rad].

        ``reference[i] = r(t_k + i·Ts)`` [rad], ``i = 0..H``; ``model`` is the current estimate
        (None while there is none: model-based laws then hold the valve's centre).
        """

    def prepare(self, model: ArxModel) -> None:
        """
        Do the work that depends on the model alone, now.

        The controller node calls it when a new estimate arrives, so that the ``compute`` of
        the next sample, on the loop's critical path, finds it done (GPC's rebuild is ~60 µs).
        """

    def reset(self) -> None:
        """Forget all internal state."""


def make_law(name: str, config: Any = None, *, fallback: GpcConfig | None = None,
             sample_time: float | None = None, **fields: Any) -> ControlLaw:
    """
    Build the law ``name`` ('mvc' | 'gpc' | 'pid').

    Parameters
    ----------
    name : str
        Which law.
    config : MvcConfig | GpcConfig | PidConfig, optional
        Its configuration (defaults when omitted).
    fallback : GpcConfig, optional
        For ``mvc``: the tuning of its GPC fallback.
    sample_time : float, optional
        ``Ts`` [s] of the loop: sets ``PidConfig.sample_time``; the model-based laws take
        ``Ts`` from their model and ignore it.
    **fields
        Field values overriding ``config`` (e.g. ``make_law('gpc', horizon=30)``); an unknown
        field or a value out of its range raises :class:`~pam_sim.parameters.ConfigError`.

    """
    if name not in CONFIG_TYPES:
        raise UnknownLawError(name)
    config_type = CONFIG_TYPES[name]
    if name == 'pid' and sample_time is not None:
        fields = {'sample_time': sample_time, **fields}
    if config is None:
        config = from_mapping(config_type, fields)
    elif not isinstance(config, config_type):
        raise ConfigError(f'law {name!r} takes a {config_type.__name__}, '
                          f'got {type(config).__name__}')
    elif fields:
        unknown = sorted(set(fields) - {f.name for f in dataclasses.fields(config_type)})
        if unknown:
            raise ConfigError(f'unknown {config_type.__name__} field(s): {", ".join(unknown)}')
        config = dataclasses.replace(config, **fields)
        validate(config)
    if name == 'mvc':
        return MvcLaw(config, fallback)
    if name == 'gpc':
        return GpcLaw(config)
    return PidLaw(config)
