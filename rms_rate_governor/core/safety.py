"""
The safety checksum: one short digest of every setting that changes what the governor allows.

``safety_checksum(config, urdf)`` is the first 8 hex digits of the SHA-256 of
:func:`canonical_text`: one line per covered parameter, sorted by name, ``name<TAB>type<TAB>value``
(doubles as ``%.17g``, which gives every double back exactly; arrays as ``[a,b,...]``; strings
and string arrays as JSON; booleans ``true``/``false``), then ``urdf<TAB>sha256<TAB>`` and the
SHA-256 of the URDF's text (UTF-8). The values are the validated ones as given (a per-joint
array given as one value stays one value), so a params file, a running node and a bag that
records the parameters give the same digest for the same configuration, on any machine.

Covered: every parameter of the contract but :data:`NOT_COVERED`, which change neither the
allowed speed nor when the output is zero: the message type (``stamped``), whether the URDF is
republished, the diagnostics' period, where the URDF comes from (``urdf_file``,
``robot_description``: its content is covered instead, so a copy elsewhere is the same), who may
change the rest (``tuning``) and the digest a node is told to expect
(``expected_safety_checksum``, which cannot be part of what it digests). The covered parameters
are the safety parameters: ``tuning: locked`` refuses each of them at run time.

:func:`safety_yaml` is the record of a configuration: a ROS params file of the safety
parameters whose ``expected_safety_checksum`` is their digest, so that starting a node from it
gives that configuration or no node.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

import hashlib
import json
from typing import Any, List, Sequence

import numpy as np

from .governor import urdf_text
from .params import build_config, GovernorConfig, load_yaml_files, NOT_SAFETY, PARAMETERS, \
    params_yaml

NOT_COVERED = NOT_SAFETY
COVERED = tuple(sorted(spec.name for spec in PARAMETERS if spec.name not in NOT_COVERED))


def _value_text(kind: str, value: Any) -> str:
    if kind == 'double':
        return '%.17g' % float(value)
    if kind == 'double_array':
        return '[' + ','.join('%.17g' % float(v) for v in np.asarray(value).ravel()) + ']'
    if kind == 'bool':
        return 'true' if value else 'false'
    if kind == 'string':
        return json.dumps(str(value))
    if kind == 'string_array':
        return json.dumps([str(v) for v in value])
    raise AssertionError(kind)


def canonical_text(config: GovernorConfig, urdf: str) -> str:
    """Return the text the checksum digests (see the module)."""
    kinds = {spec.name: spec.kind for spec in PARAMETERS}
    lines: List[str] = [f'{name}\t{kinds[name]}\t{_value_text(kinds[name], getattr(config, name))}'
                        for name in COVERED]
    lines.append('urdf\tsha256\t' + hashlib.sha256(urdf.encode('utf-8')).hexdigest())
    return '\n'.join(lines) + '\n'


def safety_checksum(config: GovernorConfig, urdf: str) -> str:
    """Return the first 8 hex digits of the SHA-256 of :func:`canonical_text`."""
    return hashlib.sha256(canonical_text(config, urdf).encode('utf-8')).hexdigest()[:8]


def files_checksum(paths: Sequence[str]) -> str:
    """
    Return the safety checksum of parameter files, later ones over earlier, with their URDF.

    :raises ParameterError: when the files do not give a valid configuration
    :raises rms_rate_governor.core.model.ModelError: when the URDF they name cannot be read
    """
    config = build_config(load_yaml_files(paths))
    return safety_checksum(config, urdf_text(config))


def plain(value: Any) -> Any:
    """Return a parameter value as plain Python: lists for arrays and tuples, floats as given."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def value_text(value: Any) -> str:
    """Return a parameter value for a log line: JSON, whose floats give the double back."""
    return json.dumps(plain(value))


def safety_yaml(config: GovernorConfig, urdf: str, node: str = '/rate_governor') -> str:
    """
    Return the safety configuration as a ROS 2 params file for ``node``.

    It holds every covered parameter (but the empty lists, which read as their defaults: ROS
    params files cannot type an empty list), ``tuning``, ``urdf_file`` when the URDF came from a
    file, and ``expected_safety_checksum``: the digest of all of it. A node started from it
    either has this configuration or refuses to start; ``rms_rate_limit --config FILE --json``
    prints the same digest when it finds the same URDF.

    :param config: the configuration
    :param urdf: the URDF's text
    :param node: the node's fully qualified name
    """
    checksum = safety_checksum(config, urdf)
    values = {name: plain(getattr(config, name)) for name in COVERED}
    values = {name: value for name, value in values.items() if value != []}
    values['tuning'] = config.tuning
    values['expected_safety_checksum'] = checksum
    if config.robot_description:
        source = 'robot_description (give the same text to reproduce it)'
    else:
        source = config.urdf_file or 'the bundled SRMS URDF'
        if config.urdf_file:
            values['urdf_file'] = config.urdf_file
    head = (f'# Safety configuration of {node} (rms_rate_governor): safety checksum {checksum}\n'
            f'# tuning {config.tuning}; URDF from {source}, sha256 '
            f'{hashlib.sha256(urdf.encode("utf-8")).hexdigest()}\n')
    return head + params_yaml(node, values)
