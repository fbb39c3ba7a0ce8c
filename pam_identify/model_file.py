"""
Read and write identified models as ROS 2 parameter files (``--params-file``).

The file format, also given in ``msg_conventions.md``::

    /**:
      ros__parameters:
        model:
          a: [a1, a2]            # A(q^-1) = 1 + a1 q^-1 + a2 q^-2
          b: [b1, b2]            # B(q^-1) = b1 q^-1 + b2 q^-2
          delay: 1               # extra dead time d [samples]
          integrator: false      # true: A Δy = q^-d B u + c
          offset: 0.0            # c [output_unit]
          sample_time: 0.01      # [s]
          input_offset: 5.0      # [V]
          output_unit: rad
          covariance: [...]      # optional, row-major n×n over [a, b, (c)]
          noise_variance: 3.0e-06  # optional σ² of the equation error [output_unit²]

``covariance`` is the parameter covariance ``σ² (ΦᵀΦ)⁻¹`` of least squares over the data's
regression (for a GA/MGA model with that model's own ``σ²``, ``equation_error_fit``) and
``noise_variance`` that ``σ²``: the variance of the equation (one-step prediction) error, of
``Δy`` with an integrator. The estimator starts from ``C0 = covariance / noise_variance``
(``pam_control.mrls``). Either key may be absent (a hand-written file).

The ``/**`` wildcard makes the same file load into ``mrls_estimator`` and ``mvc_controller``.
"""

from __future__ import annotations

import math
import numbers
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from pam_identify.arx import ArxModel, ModelError
from pam_sim.yaml_file import YamlFileError, read_yaml

__all__ = ['MODEL_PARAMETER_PREFIX', 'model_to_parameters', 'model_from_parameters',
           'save_model', 'load_model']

MODEL_PARAMETER_PREFIX = 'model'


def model_to_parameters(model: ArxModel) -> dict[str, Any]:
    """Build the ``model:`` mapping of a parameter file for ``model``."""
    params: dict[str, Any] = {
        'a': [float(v) for v in model.a],
        'b': [float(v) for v in model.b],
        'delay': int(model.delay),
        'integrator': bool(model.integrator),
        'offset': float(model.offset),
        'sample_time': float(model.sample_time),
        'input_offset': float(model.input_offset),
        'output_unit': model.output_unit,
    }
    if model.covariance is not None:
        params['covariance'] = [float(v) for v in np.asarray(model.covariance).ravel()]
    if model.noise_variance is not None:
        params['noise_variance'] = float(model.noise_variance)
    return params


def model_from_parameters(params: Mapping[str, Any]) -> ArxModel:
    """Build a model from the ``model:`` mapping (or ROS parameters ``model.*`` without prefix)."""
    try:
        a = [float(v) for v in params['a']]
        b = [float(v) for v in params['b']]
    except KeyError as err:
        raise ModelError(f'model is missing the key {err.args[0]!r}') from None
    except (TypeError, ValueError):
        raise ModelError('model.a and model.b must be lists of numbers') from None
    covariance = None
    flat = params.get('covariance')
    if flat is not None and len(flat) > 0:
        flat_array = np.asarray(flat, dtype=float)
        n = int(round(np.sqrt(flat_array.size)))
        if n * n != flat_array.size:
            raise ModelError(f'model.covariance must hold n*n values, got {flat_array.size}')
        covariance = flat_array.reshape(n, n)
    return ArxModel(
        a=tuple(a), b=tuple(b),
        delay=_delay(params.get('delay', 0)),
        integrator=_integrator(params.get('integrator', False)),
        offset=float(params.get('offset', 0.0)),
        sample_time=float(params.get('sample_time', 0.01)),
        input_offset=float(params.get('input_offset', 5.0)),
        output_unit=str(params.get('output_unit', 'rad')),
        covariance=covariance,
        noise_variance=params.get('noise_variance'),
    )


def _delay(value: Any) -> int:
    """``model.delay`` as an int: a whole number of samples >= 0 (``2.0`` too), never rounded."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not (
            math.isfinite(value) and float(value).is_integer() and value >= 0):
        raise ModelError(f'model.delay must be a whole number of samples >= 0, got {value!r}')
    return int(value)


def _integrator(value: Any) -> bool:
    """``model.integrator`` as a bool: YAML ``true``/``false`` only, not a string or a number."""
    if not isinstance(value, (bool, np.bool_)):
        raise ModelError(f'model.integrator must be true or false, got {value!r}')
    return bool(value)


def save_model(path: Path | str, model: ArxModel, comment: str = '') -> None:
    """
    Write ``model`` as a ROS 2 parameter file (``/**: ros__parameters: model: ...``).

    Written to a temporary file beside ``path`` and renamed over it: a reader never sees half
    a file, and a failed write leaves the former file as it was. A symbolic link is followed
    (the file it names is replaced, the link kept); the file keeps the mode of the one it
    replaces, a new one gets 0644 (mkstemp's 0600 would hide the model from other users).
    """
    document = {'/**': {'ros__parameters': {MODEL_PARAMETER_PREFIX: model_to_parameters(model)}}}
    text = yaml.safe_dump(document, sort_keys=False, default_flow_style=None)
    header = ''.join(f'# {line}\n' for line in comment.splitlines())
    target = Path(os.path.realpath(path))
    mode = target.stat().st_mode & 0o7777 if target.is_file() else 0o644
    handle, temporary = tempfile.mkstemp(prefix=f'.{target.name}.', dir=target.parent)
    try:
        with os.fdopen(handle, 'w') as stream:
            os.fchmod(stream.fileno(), mode)
            stream.write(header + text)
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def load_model(path: Path | str) -> ArxModel:
    """Read a model written by :func:`save_model` (or any params file holding ``model:``)."""
    try:
        document = read_yaml(path)
    except OSError as err:
        raise ModelError(f'Could not read model file {path}: {err}') from None
    except YamlFileError as err:
        raise ModelError(f'model file {err}') from None
    if not isinstance(document, dict):
        raise ModelError(f'{path} is not a ROS 2 parameter file')
    for node_section in document.values():
        params = (node_section or {}).get('ros__parameters', {}) if isinstance(
            node_section, dict) else {}
        if MODEL_PARAMETER_PREFIX in params:
            return model_from_parameters(params[MODEL_PARAMETER_PREFIX])
    raise ModelError(f'{path} holds no "model:" under ros__parameters')
