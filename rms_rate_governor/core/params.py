"""
The parameter contract: every parameter's name, type, default, unit, range and description.

The node declares its parameters from :data:`PARAMETERS`; :func:`build_config` validates a full
set of values as a whole and returns one immutable :class:`GovernorConfig`, so the governor
never sees half an update. Defaults describe the bundled Shuttle RMS carrying the paper's
32,000 lbm payload.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

from dataclasses import dataclass
import math
import re
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from .mass import MassProperties, MassPropertiesError

MODES = ('proportional', 'full_deflection', 'clip')
ESTIMATORS = ('braked_stop', 'paper')
REDUNDANCY = ('min_norm', 'weighted', 'locked')
TUNING = ('locked', 'open')

SRMS_JOINTS = ('shoulder_yaw', 'shoulder_pitch', 'elbow_pitch', 'wrist_pitch', 'wrist_yaw',
               'wrist_roll')
# Brake slip torques fitted to the paper's translational tables [N m]
# (docs/arms.md#brake-torques).
SRMS_BRAKES = (805.0, 805.0, 565.0, 281.0, 281.0, 281.0)
# SRMS coarse joint rates, PL ID 0: 1.27, 1.27, 1.78, 2.64, 2.64, 2.64 deg/s [rad/s].
SRMS_COARSE_RATES = tuple(round(math.radians(d), 6) for d in (1.27, 1.27, 1.78, 2.64, 2.64, 2.64))
FT = 0.3048
LBM = 0.45359237


def cylinder_payload(mass: float, diameter: float = 4.572, length: float = 18.288,
                     grapple_offset: float = 2.286) -> Dict[str, Any]:
    """
    Return payload parameters for a homogeneous cylinder grappled on its side at the midpoint.

    The cylinder's CoM lies ``grapple_offset`` along the tool x axis, its axis along tool y
    (the paper's payloads: 15 ft diameter; the length 60 ft is an estimate,
    docs/arms.md#mass-properties).

    :param mass: [kg]
    :param diameter: [m]
    :param length: [m]
    :param grapple_offset: tip to CoM [m]
    """
    r = diameter / 2.0
    across = mass * (3.0 * r * r + length * length) / 12.0
    along = mass * r * r / 2.0
    return {'payload_mass': mass, 'payload_com': [grapple_offset, 0.0, 0.0],
            'payload_inertia': [across, 0.0, 0.0, along, 0.0, across]}


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter of the contract.

    :param name: ROS parameter name
    :param kind: ``double``, ``double_array``, ``string``, ``string_array``, ``bool``
    :param default: default value
    :param unit: unit, or '' for dimensionless
    :param description: what it means
    :param lower: inclusive lower bound of a double, or of every element of a double array
    :param upper: inclusive upper bound
    :param read_only: structural: fixed once the node starts
    :param choices: allowed strings
    :param frame: the frame the value is expressed in, when it has one
    """

    name: str
    kind: str
    default: Any
    unit: str
    description: str
    lower: Optional[float] = None
    upper: Optional[float] = None
    read_only: bool = False
    choices: Optional[Tuple[str, ...]] = None
    frame: str = ''

    def range_text(self) -> str:
        """Return the range as text for tables and descriptors."""
        if self.choices:
            return ' | '.join(self.choices)
        if self.lower is None and self.upper is None:
            return ''
        low = '-inf' if self.lower is None else f'{self.lower:g}'
        high = 'inf' if self.upper is None else f'{self.upper:g}'
        return f'[{low}, {high}]'


_PAYLOAD_32K = cylinder_payload(32000.0 * LBM)

PARAMETERS: Tuple[ParamSpec, ...] = (
    ParamSpec('urdf_file', 'string', '', '', 'Path of the arm URDF; empty: the bundled SRMS '
              'URDF. Ignored when robot_description is set.', read_only=True),
    ParamSpec('robot_description', 'string', '', '', 'URDF text of the arm; when set it is '
              'used instead of urdf_file.', read_only=True),
    ParamSpec('joint_names', 'string_array', list(SRMS_JOINTS), '', 'Governed joints, in the '
              'order of every per-joint array; other URDF joints are locked at zero.',
              read_only=True),
    ParamSpec('base_frame', 'string', 'orbiter', '', 'URDF frame of the manipulating body '
              '(the base).', read_only=True),
    ParamSpec('tool_frame', 'string', 'ee_tip', '', 'URDF frame at the tool tip.',
              read_only=True),
    ParamSpec('command_frame', 'string', 'orbiter_body', '', 'URDF frame in whose axes '
              'commands and outputs are expressed.', read_only=True),
    ParamSpec('stamped', 'bool', False, '', 'Use geometry_msgs/TwistStamped on ~/cmd_in and '
              '~/cmd_out instead of Twist.', read_only=True),
    ParamSpec('publish_robot_description', 'bool', False, '', 'Publish the URDF in use on '
              'robot_description (std_msgs/String, transient local), for graphs without a '
              'robot_state_publisher.', read_only=True),
    ParamSpec('mode', 'string', 'full_deflection', '', 'How the limit is applied to the '
              'command.', choices=MODES),
    ParamSpec('estimator', 'string', 'braked_stop', '', 'How the safe speed is estimated: '
              'braked_stop, the integrated braked stop of the whole free-floating chain (brake '
              'delay, joint compliance and the declared tolerances included), or paper, the '
              "paper's two-body ramp (it can overshoot the limits).", choices=ESTIMATORS),
    ParamSpec('brake_delay', 'double', 0.0, 's', 'Time from the stop decision to brake '
              'engagement, during which the chain coasts with zero joint torque.', lower=0.0,
              upper=10.0),
    ParamSpec('speed_margin', 'double', 1.0, '', 'Factor on the estimated safe speed (1: '
              'none); travel scales with its square.', lower=1e-3, upper=1.0),
    ParamSpec('joint_stiffness', 'double_array', [0.0], 'N m/rad', 'Torsional stiffness '
              'between each brake and its link, one value for every joint or one per joint '
              '(joint_names order); 0: rigid. braked_stop only.', lower=0.0, upper=1e12),
    ParamSpec('joint_rotor_inertia', 'double_array', [0.0], 'kg m^2', "The brake side's "
              'inertia reflected to the joint (a motor rotor and gears: the gear ratio squared '
              'times their inertia, docs/algorithm.md), one value for every joint or one per '
              'joint. With joint_stiffness a body of its own between brake and spring (0: a '
              "massless brake side); on a rigid joint it adds to the joint's inertia. "
              'braked_stop only.', lower=0.0, upper=1e9),
    ParamSpec('joint_damping', 'double_array', [0.0], 'N m s/rad', 'Viscous damping of each '
              'joint spring, in parallel with it, one value for every joint or one per joint. '
              'Needs joint_stiffness and joint_rotor_inertia > 0 on that joint. braked_stop '
              'only.', lower=0.0, upper=1e12),
    ParamSpec('brake_torque_tolerance', 'double_array', [0.0], '', 'Relative tolerance of the '
              'brake slip torques, one value for every joint or one per joint: the speed is '
              'vouched for with each torque at either end of [1 - tol, 1 + tol] times '
              'brake_torques, every corner of the box with the other declared tolerances '
              '(docs/algorithm.md). braked_stop only.', lower=0.0, upper=0.9),
    ParamSpec('payload_mass_tolerance', 'double', 0.0, '', 'Relative tolerance of '
              'payload_mass (the inertia scales with it). braked_stop only.', lower=0.0,
              upper=0.9),
    ParamSpec('payload_com_tolerance', 'double', 0.0, 'm', 'Tolerance of each coordinate of '
              'payload_com (a box around it, tool_frame). braked_stop only.', lower=0.0,
              upper=100.0),
    ParamSpec('base_mass_tolerance', 'double', 0.0, '', 'Relative tolerance of base_mass (the '
              'inertia scales with it). braked_stop only.', lower=0.0, upper=0.9),
    ParamSpec('brake_torques', 'double_array', list(SRMS_BRAKES), 'N m', 'Brake slip torque '
              'of each joint, joint_names order; >= 0, not all zero.', lower=0.0, upper=1e7),
    ParamSpec('stop_distance', 'double', 2.0 * FT, 'm', 'Allowed tip travel after the brakes '
              'are applied.', lower=1e-4, upper=100.0),
    ParamSpec('stop_angle', 'double', math.radians(10.0), 'rad', 'Allowed rotation after the '
              'brakes are applied.', lower=1e-4, upper=math.pi),
    ParamSpec('stop_time', 'double', 0.0, 's', 'Longest allowed braked stop, from the stop '
              'decision (brake delay included) until every brake holds; 0: no limit. Must '
              'exceed brake_delay. braked_stop only.', lower=0.0, upper=1e4),
    ParamSpec('keepout_boxes', 'double_array', [], 'm', 'Keep-out boxes, axis-aligned, 6 '
              'values each: min x, y, z then max x, y, z. No corner of payload_box and not the '
              'tool origin may come within clearance_margin of any zone along the predicted '
              'braked stop. braked_stop only.', frame='base_frame'),
    ParamSpec('keepout_half_spaces', 'double_array', [], 'm', 'Keep-out half-spaces, 6 '
              'values each: a point on the boundary plane, then its normal (any length > 0) '
              'pointing out of the keep-out side into free space. braked_stop only.',
              frame='base_frame'),
    ParamSpec('keepout_names', 'string_array', [], '', 'Names of the zones on /diagnostics '
              'and ~/markers: the boxes first, then the half-spaces; empty: box0, box1, ..., '
              'half_space0, ....'),
    ParamSpec('payload_box', 'double_array', [], 'm', "The payload's extent: centre x, y, z "
              'then half-extents x, y, z, axes of the tool frame; empty: only the tool origin '
              'keeps clear of the zones.', frame='tool_frame'),
    ParamSpec('clearance_margin', 'double', 0.0, 'm', 'Smallest allowed distance of any '
              'payload_box corner and of the tool origin from any keep-out zone along the '
              'predicted braked stop.', lower=0.0, upper=100.0),
    ParamSpec('base_mass', 'double', 220000.0 * LBM, 'kg', 'Mass of the manipulating body.',
              lower=1e-6, upper=1e9),
    ParamSpec('base_com', 'double_array', [1090.0 * 0.0254, 0.0, 375.0 * 0.0254], 'm',
              'Centre of mass of the manipulating body.', frame='base_frame'),
    ParamSpec('base_inertia', 'double_array', [1.07e6, 0.0, 0.0, 7.80e6, 0.0, 8.19e6],
              'kg m^2', 'Inertia of the manipulating body about its CoM, '
              '[ixx, ixy, ixz, iyy, iyz, izz].', frame='base_frame'),
    ParamSpec('payload_mass', 'double', _PAYLOAD_32K['payload_mass'], 'kg', 'Mass of the '
              'payload.', lower=1e-6, upper=1e9),
    ParamSpec('payload_com', 'double_array', _PAYLOAD_32K['payload_com'], 'm', 'Centre of '
              'mass of the payload.', frame='tool_frame'),
    ParamSpec('payload_inertia', 'double_array', _PAYLOAD_32K['payload_inertia'], 'kg m^2',
              'Inertia of the payload about its CoM, [ixx, ixy, ixz, iyy, iyz, izz].',
              frame='tool_frame'),
    ParamSpec('nominal_linear_speed', 'double', 0.153 * FT, 'm/s', 'Constant conservative '
              "translation limit of full_deflection mode below the threshold (the paper's old "
              'limit).', lower=0.0, upper=100.0),
    ParamSpec('nominal_angular_speed', 'double', math.radians(0.498), 'rad/s', 'Constant '
              'conservative rotation limit of full_deflection mode below the threshold.',
              lower=0.0, upper=100.0),
    ParamSpec('max_linear_speed', 'double', 2.0 * FT, 'm/s', "Absolute cap on the tip's "
              'translation speed.', lower=1e-9, upper=100.0),
    ParamSpec('max_angular_speed', 'double', math.radians(4.76), 'rad/s', 'Absolute cap on '
              "the tip's rotation speed.", lower=1e-9, upper=100.0),
    ParamSpec('joint_rate_limits', 'double_array', list(SRMS_COARSE_RATES), 'rad/s',
              'Largest joint rate of each joint, joint_names order; the output is scaled so '
              'that no joint exceeds it.', lower=1e-9, upper=1e3),
    ParamSpec('linear_full_scale', 'double', 1.0, 'm/s', 'Input value of one translation axis '
              'that means full deflection (proportional, full_deflection).', lower=1e-9,
              upper=1e6),
    ParamSpec('angular_full_scale', 'double', 1.0, 'rad/s', 'Input value of one rotation axis '
              'that means full deflection (proportional, full_deflection).', lower=1e-9,
              upper=1e6),
    ParamSpec('full_deflection_threshold', 'double', 0.98, '', 'Deflection of any axis of a '
              'stick at which full_deflection mode switches to the maximum safe speed.',
              lower=0.01, upper=1.0),
    ParamSpec('joint_state_timeout', 'double', 0.5, 's', 'Joint states older than this (by '
              'receipt time and, when set, by stamp) zero the output.', lower=1e-3,
              upper=60.0),
    ParamSpec('command_timeout', 'double', 0.25, 's', 'With no command for this long one zero '
              'twist is published.', lower=1e-3, upper=60.0),
    ParamSpec('singularity_damping', 'double', 1e-6, '', 'Damping of the Jacobian '
              "pseudo-inverse (in the Jacobian's units, m and 1).", lower=0.0, upper=1.0),
    ParamSpec('redundancy', 'string', 'min_norm', '', 'The joint rates that carry a twist, as '
              "the arm's rate controller resolves them (a mismatch voids the prediction, "
              'docs/arms.md): min_norm, the damped pseudo-inverse; weighted, the one that '
              'minimises the sum of joint_weights times the squared joint rates; locked, '
              'locked_joint held and the other joints solving the twist.', choices=REDUNDANCY),
    ParamSpec('joint_weights', 'double_array', [1.0], '', 'Weights of the joint rates with '
              'redundancy weighted, one value for every joint or one per joint; a larger weight '
              'moves its joint less.', lower=1e-9, upper=1e9),
    ParamSpec('locked_joint', 'string', '', '', 'The joint held with redundancy locked (one '
              'of joint_names; the arm needs at least 7 joints).'),
    ParamSpec('direction_tolerance', 'double', 0.01, '', 'Largest relative residual '
              '|J qdot - xi| / |xi| at which a direction counts as reachable; beyond it the '
              'output is zero.', lower=1e-9, upper=0.5),
    ParamSpec('single_source', 'bool', True, '', 'Give zero while ~/cmd_in has more than one '
              'publisher (merge operators upstream, e.g. with twist_mux).'),
    ParamSpec('tuning', 'string', 'locked', '', 'locked: no safety parameter (every one '
              'but stamped, publish_robot_description, diagnostic_period and the URDF source) '
              'can be changed at run time; open: they can, and each change is logged at WARN '
              'and published on ~/safety_config (docs/security.md).', read_only=True,
              choices=TUNING),
    ParamSpec('expected_safety_checksum', 'string', '', '', 'When set (8 hex digits), the '
              'node refuses to start unless its safety checksum is this one.', read_only=True),
    ParamSpec('diagnostic_period', 'double', 0.5, 's', 'Period of /diagnostics (a change of '
              'level is published at once).', lower=0.01, upper=60.0),
)

SPECS: Dict[str, ParamSpec] = {spec.name: spec for spec in PARAMETERS}
# The parameters that change neither the allowed speed nor when the output is zero; every other
# one is a safety parameter: in the safety checksum (safety.py), refused at run time with
# tuning locked.
NOT_SAFETY = ('stamped', 'publish_robot_description', 'diagnostic_period', 'urdf_file',
              'robot_description', 'tuning', 'expected_safety_checksum')


class ParameterError(ValueError):
    """A parameter set that cannot be used; the message says which value and why."""


@dataclass(frozen=True)
class GovernorConfig:
    """
    One validated, immutable parameter snapshot. Arrays are in ``joint_names`` order.

    Fields are the parameters of :data:`PARAMETERS` (numpy arrays for double arrays), plus the
    derived ``base`` and ``payload`` :class:`~rms_rate_governor.core.mass.MassProperties`, the
    per-joint ``stiffness``, ``rotor_inertia``, ``damping`` and ``brake_tolerance``
    (``joint_stiffness``, ``joint_rotor_inertia``, ``joint_damping`` and
    ``brake_torque_tolerance`` with one value given for every joint spread to all),
    ``springs`` (the first three stacked, 3 x N, as the stop kernel takes them),
    ``zone_names``, one name per keep-out zone (boxes, then half-spaces), and ``rate_scale``
    (:func:`_check_redundancy`).
    """

    urdf_file: str
    robot_description: str
    joint_names: Tuple[str, ...]
    base_frame: str
    tool_frame: str
    command_frame: str
    stamped: bool
    publish_robot_description: bool
    mode: str
    estimator: str
    brake_delay: float
    speed_margin: float
    joint_stiffness: np.ndarray
    joint_rotor_inertia: np.ndarray
    joint_damping: np.ndarray
    brake_torque_tolerance: np.ndarray
    payload_mass_tolerance: float
    payload_com_tolerance: float
    base_mass_tolerance: float
    brake_torques: np.ndarray
    stop_distance: float
    stop_angle: float
    stop_time: float
    keepout_boxes: np.ndarray
    keepout_half_spaces: np.ndarray
    keepout_names: Tuple[str, ...]
    payload_box: np.ndarray
    clearance_margin: float
    base_mass: float
    base_com: np.ndarray
    base_inertia: np.ndarray
    payload_mass: float
    payload_com: np.ndarray
    payload_inertia: np.ndarray
    nominal_linear_speed: float
    nominal_angular_speed: float
    max_linear_speed: float
    max_angular_speed: float
    joint_rate_limits: np.ndarray
    linear_full_scale: float
    angular_full_scale: float
    full_deflection_threshold: float
    joint_state_timeout: float
    command_timeout: float
    singularity_damping: float
    redundancy: str
    joint_weights: np.ndarray
    locked_joint: str
    direction_tolerance: float
    single_source: bool
    tuning: str
    expected_safety_checksum: str
    diagnostic_period: float
    base: MassProperties
    payload: MassProperties
    stiffness: np.ndarray
    rotor_inertia: np.ndarray
    damping: np.ndarray
    springs: np.ndarray
    brake_tolerance: np.ndarray
    zone_names: Tuple[str, ...]
    rate_scale: np.ndarray

    def as_dict(self) -> Dict[str, Any]:
        """Return the parameter values as plain Python (lists for arrays)."""
        out = {}
        for spec in PARAMETERS:
            value = getattr(self, spec.name)
            out[spec.name] = value.tolist() if isinstance(value, np.ndarray) else (
                list(value) if isinstance(value, tuple) else value)
        return out


def defaults() -> Dict[str, Any]:
    """Return every parameter's default value."""
    return {spec.name: (list(spec.default) if isinstance(spec.default, list) else spec.default)
            for spec in PARAMETERS}


def _check_value(spec: ParamSpec, value: Any) -> Any:
    if spec.kind == 'double':
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{spec.name} must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f'{spec.name} must be finite, got {value}')
        if spec.lower is not None and value < spec.lower:
            raise ParameterError(f'{spec.name} = {value} [{spec.unit}] is below {spec.lower:g}')
        if spec.upper is not None and value > spec.upper:
            raise ParameterError(f'{spec.name} = {value} [{spec.unit}] is above {spec.upper:g}')
        return value
    if spec.kind == 'double_array':
        try:
            arr = np.array([float(v) for v in value], dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f'{spec.name} must be a list of numbers, got {value!r}')
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f'{spec.name} has non-finite values: {arr.tolist()}')
        if spec.lower is not None and np.any(arr < spec.lower):
            raise ParameterError(f'{spec.name} = {arr.tolist()} [{spec.unit}] has values '
                                 f'below {spec.lower:g}')
        if spec.upper is not None and np.any(arr > spec.upper):
            raise ParameterError(f'{spec.name} = {arr.tolist()} [{spec.unit}] has values '
                                 f'above {spec.upper:g}')
        arr.setflags(write=False)
        return arr
    if spec.kind == 'string':
        if not isinstance(value, str):
            raise ParameterError(f'{spec.name} must be a string, got {value!r}')
        if spec.choices and value not in spec.choices:
            raise ParameterError(f'{spec.name} = {value!r} is not one of {list(spec.choices)}')
        return value
    if spec.kind == 'string_array':
        if isinstance(value, str) or not all(isinstance(v, str) for v in value):
            raise ParameterError(f'{spec.name} must be a list of strings, got {value!r}')
        return tuple(value)
    if spec.kind == 'bool':
        if not isinstance(value, bool):
            raise ParameterError(f'{spec.name} must be true or false, got {value!r}')
        return value
    raise AssertionError(spec.kind)


def _check_zones(checked: Dict[str, Any]) -> None:
    """Validate stop_time, the keep-out zones and payload_box; add ``zone_names``."""
    boxes, planes = checked['keepout_boxes'], checked['keepout_half_spaces']
    for name, arr in (('keepout_boxes', boxes), ('keepout_half_spaces', planes)):
        if arr.size % 6:
            raise ParameterError(f'{name} has {arr.size} values: give 6 per zone')
    for k, box in enumerate(boxes.reshape(-1, 6)):
        if not np.all(box[:3] < box[3:]):
            raise ParameterError(f'keepout_boxes zone {k}: min {box[:3].tolist()} must be below '
                                 f'max {box[3:].tolist()} on every axis [m]')
    for k, plane in enumerate(planes.reshape(-1, 6)):
        if not np.linalg.norm(plane[3:]) > 1e-9:
            raise ParameterError(f'keepout_half_spaces zone {k}: its normal '
                                 f'{plane[3:].tolist()} has no direction')
    box = checked['payload_box']
    if box.size not in (0, 6):
        raise ParameterError(f'payload_box has {box.size} values: give none or 6 (centre x, y, '
                             'z, half-extents x, y, z) [m]')
    if box.size and not np.all(box[3:] >= 0.0):
        raise ParameterError(f'payload_box half-extents {box[3:].tolist()} must be >= 0 [m]')
    count = boxes.size // 6 + planes.size // 6
    names = checked['keepout_names']
    if names and len(names) != count:
        raise ParameterError(f'keepout_names has {len(names)} names for {count} zones')
    checked['zone_names'] = names or tuple(
        [f'box{k}' for k in range(boxes.size // 6)] +
        [f'half_space{k}' for k in range(planes.size // 6)])
    if checked['estimator'] == 'paper' and (count or checked['stop_time'] > 0.0):
        raise ParameterError('keep-out zones and stop_time need a predicted stop: they apply '
                             'with estimator braked_stop only')
    if 0.0 < checked['stop_time'] <= checked['brake_delay']:
        raise ParameterError(f'stop_time = {checked["stop_time"]} s must exceed brake_delay = '
                             f'{checked["brake_delay"]} s (or be 0: no limit)')


def _check_springs(checked: Dict[str, Any]) -> None:
    """
    Check the joint springs' damping and add ``springs``: stiffness, damping, rotor inertia.

    Damping needs a spring and a brake side with inertia: a massless brake side behind a damper
    has no equation of motion of its own.
    """
    stiffness, damping, rotor = checked['stiffness'], checked['damping'], \
        checked['rotor_inertia']
    bad = np.flatnonzero((damping > 0.0) & ~((stiffness > 0.0) & (rotor > 0.0)))
    if bad.size:
        raise ParameterError(
            f'joint_damping > 0 on joints {bad.tolist()} needs joint_stiffness > 0 and '
            f'joint_rotor_inertia > 0 there')
    springs = np.vstack((stiffness, damping, rotor))
    springs.setflags(write=False)
    checked['springs'] = springs


def _check_redundancy(checked: Dict[str, Any]) -> None:
    """
    Check the redundancy resolution and add ``rate_scale``, the joint rates' scale ``S``.

    The rates that carry a twist ``xi`` are ``S (J S)^+ xi``: with ``S = W^(-1/2)`` they minimise
    ``qdot^T W qdot`` (``weighted``; ``min_norm`` is ``W = 1``), and a zero on one joint holds
    it (``locked``). ``joint_weights`` and ``locked_joint`` may be set whatever the mode (so
    that one ``ros2 param set`` at a time can switch), but the mode in force needs its own.
    """
    names, mode = checked['joint_names'], checked['redundancy']
    n = len(names)
    weights = checked['joint_weights']
    if weights.size not in (1, n):
        raise ParameterError(f'joint_weights has {weights.size} values: give one for every '
                             f'joint or one per joint ({n})')
    scale = np.ones(n)
    if mode == 'weighted':
        scale = 1.0 / np.sqrt(np.broadcast_to(weights, (n,)))
    elif mode == 'locked':
        if checked['locked_joint'] not in names:
            raise ParameterError(f'redundancy locked needs locked_joint, one of {list(names)}; '
                                 f'got {checked["locked_joint"]!r}')
        if n < 7:
            raise ParameterError(f'redundancy locked holds one of {n} joints, which leaves '
                                 f'{n - 1} for the 6 components of a twist: it needs an arm '
                                 'of at least 7 joints')
        scale[names.index(checked['locked_joint'])] = 0.0
    scale.setflags(write=False)
    checked['rate_scale'] = scale


def build_config(values: Mapping[str, Any]) -> GovernorConfig:
    """
    Validate a complete or partial set of parameter values as a whole.

    Missing names take their defaults; unknown names are an error (they are usually typos).

    :param values: parameter name -> value
    :raises ParameterError: with the reason, when any value or combination is invalid
    """
    unknown = sorted(set(values) - set(SPECS))
    if unknown:
        raise ParameterError(f'unknown parameters {unknown}')
    merged = defaults()
    merged.update(values)
    checked = {name: _check_value(SPECS[name], merged[name]) for name in SPECS}
    n = len(checked['joint_names'])
    if n == 0:
        raise ParameterError('joint_names is empty')
    for name in ('brake_torques', 'joint_rate_limits'):
        if checked[name].shape != (n,):
            raise ParameterError(f'{name} has {checked[name].size} values but joint_names has '
                                 f'{n} joints')
    for name, derived in (('joint_stiffness', 'stiffness'),
                          ('joint_rotor_inertia', 'rotor_inertia'),
                          ('joint_damping', 'damping'),
                          ('brake_torque_tolerance', 'brake_tolerance')):
        given = checked[name]
        if given.size not in (1, n):
            raise ParameterError(f'{name} has {given.size} values: give one for every joint or '
                                 f'one per joint ({n})')
        spread = np.full(n, given[0]) if given.size == 1 else given.copy()
        spread.setflags(write=False)
        checked[derived] = spread
    _check_springs(checked)
    _check_redundancy(checked)
    if not np.any(checked['brake_torques'] > 0.0):
        raise ParameterError('brake_torques are all zero: no joint can stop the payload')
    _check_zones(checked)
    expected = checked['expected_safety_checksum']
    if expected and re.fullmatch('[0-9a-f]{8}', expected) is None:
        raise ParameterError(f'expected_safety_checksum must be 8 lower-case hex digits (as '
                             f'rms_rate_limit --json prints it) or empty, got {expected!r}')
    for body in ('base', 'payload'):
        if checked[f'{body}_com'].shape != (3,):
            raise ParameterError(f'{body}_com needs 3 values [m], got '
                                 f'{checked[body + "_com"].size}')
        try:
            checked[body] = MassProperties.from_parameters(
                body, checked[f'{body}_mass'], checked[f'{body}_com'],
                checked[f'{body}_inertia'])
        except MassPropertiesError as err:
            raise ParameterError(str(err)) from err
    return GovernorConfig(**checked)


# the keep-out zones of a parameter set (payload_box and clearance_margin alone bind nothing)
ZONE_PARAMETERS = ('keepout_boxes', 'keepout_half_spaces', 'keepout_names')


def without_zones(values: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Return parameter values with no keep-out zone.

    For what measures the stop limits alone (the simulator's campaigns) and for the paper's
    estimator, which predicts no path and so rejects zones.
    """
    out = dict(values)
    for name in ZONE_PARAMETERS:
        out[name] = []
    return out


# Parameters every rclpy node has, which a params file may set and the contract does not hold
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')
# rcl reads a plain scalar with strtod, so 1e-6 and 1.5e3 are doubles; PyYAML's YAML 1.1 float
# needs a dot and a signed exponent and would give these strings
_EXPONENT_FLOAT = re.compile(r'^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$')


def _ros_loader():
    """Return a PyYAML loader that types numbers as rcl's parser does."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver('tag:yaml.org,2002:float', _EXPONENT_FLOAT,
                                 list('-+0123456789.'))
    return Loader


def load_yaml_parameters(path: str, node_name: str = 'rate_governor') -> Dict[str, Any]:
    """
    Read the parameters a ROS 2 parameter file gives the node ``node_name``.

    As rcl does: the ``/**`` sections first, then those naming the node (with or without a
    namespace), later values over earlier ones; numbers typed as rcl types them. rclpy's own
    parameters (``use_sim_time``, ``qos_overrides``...) are left out: they are not the contract's.

    :param path: YAML file path
    :param node_name: the node's name
    :raises ParameterError: when the file has no parameters for the node
    """
    import yaml

    try:
        with open(path, encoding='utf-8') as stream:
            doc = yaml.load(stream, Loader=_ros_loader()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ParameterError(f'cannot read {path!r}: {err}') from err
    sections = [(str(key).rstrip('/').split('/')[-1], section) for key, section in doc.items()
                if isinstance(section, dict) and 'ros__parameters' in section]
    found = [section for leaf, section in sections if leaf == '**'] + \
        [section for leaf, section in sections if leaf == node_name]
    if not found:
        raise ParameterError(f'{path!r} has no "{node_name}: ros__parameters:" section')
    values: Dict[str, Any] = {}
    for section in found:
        values.update(section['ros__parameters'] or {})
    return {name: value for name, value in values.items()
            if name not in RCLPY_PARAMETERS and name != 'qos_overrides'}


def load_yaml_files(paths: Sequence[str], node_name: str = 'rate_governor') -> Dict[str, Any]:
    """
    Read several ROS 2 parameter files as ROS takes several ``--params-file``: later over earlier.

    :param paths: the files, in order
    :param node_name: the node's name
    :raises ParameterError: when a file has no parameters for the node
    """
    values: Dict[str, Any] = {}
    for path in paths:
        values.update(load_yaml_parameters(path, node_name))
    return values


class _Key(str):
    """A mapping key of :func:`params_yaml`: written plain."""


def params_yaml(node: str, values: Mapping[str, Any]) -> str:
    """
    Return a ROS 2 params file giving ``values`` to the node ``node``, as rcl reads them back.

    Every string value is single-quoted: rcl types a plain scalar by what it parses as (a
    checksum such as ``33998e75`` would be a double, ``01234589`` an integer, ``n`` a bool), and
    a quoted one is a string. Doubles keep their dot or exponent, so they stay doubles.

    :param node: the node's fully qualified name
    :param values: parameter name -> value (plain Python: lists, floats, bools, strings)
    """
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    Dumper.add_representer(str, lambda dumper, text: dumper.represent_scalar(
        'tag:yaml.org,2002:str', text, style="'"))
    Dumper.add_representer(_Key, lambda dumper, text: dumper.represent_scalar(
        'tag:yaml.org,2002:str', str(text)))
    section = {_Key(name): values[name] for name in sorted(values)}
    doc = {_Key(node): {_Key('ros__parameters'): section}}
    return yaml.dump(doc, Dumper=Dumper, default_flow_style=None, sort_keys=False, width=100)


# The parameters a user sets first, in the README's short table (the full one is
# docs/parameters.md); both are generated from the contract and checked by test_params.py.
FIRST = ('stamped', 'mode', 'brake_torques', 'brake_torque_tolerance', 'brake_delay',
         'stop_distance', 'stop_angle', 'payload_mass', 'payload_com', 'payload_inertia')

_PAGE = """# Parameters

Generated from the contract in `rms_rate_governor/core/params.py` by
`.venv/bin/python -m rms_rate_governor.core.params > docs/parameters.md`; `test_params.py`
checks that this page and the README's short table are what the contract gives.

SI units and radians. Read-only parameters are structural and set at start-up. The others are
safety parameters, but `diagnostic_period`: with `tuning: open` they change at run time with
`ros2 param set`, or atomically with `set_parameters_atomically`, and each change is logged at
WARN and published on `~/safety_config`; with `tuning: locked`, the default, every one of them
is refused at run time (docs/security.md). A change is validated as a whole (lengths against
`joint_names`, brakes that are not all zero, mass properties that a rigid body can have,
ranges) and takes effect on the next command; a change that fails is rejected with its reason
and the previous values stay in force. Config files hold the parameters under
`rate_governor: ros__parameters:`; `config/srms_32k.yaml`, `srms_100k.yaml` and
`srms_250k.yaml` are the paper's three payloads. Per-joint arrays are in
`joint_names` order; the tolerances, `joint_stiffness`, `joint_rotor_inertia`,
`joint_damping` and `joint_weights` take one value for every joint or one per joint.

The safety checksum (`rms_rate_limit --config FILE ... --json`: `safety_checksum`) is the first 8
hex digits of the SHA-256 of every parameter below but `stamped`, `publish_robot_description`,
`diagnostic_period`, `urdf_file`, `robot_description`, `tuning` and `expected_safety_checksum`
(which change neither the allowed speed nor when the output is zero; the URDF's content is
covered instead of where it comes from), one line each, sorted by name, `name`, type and value
(doubles as `%.17g`), and of the URDF's SHA-256 (`rms_rate_governor/core/safety.py`). The same
params file gives the same digest on any machine. The node logs it at start and on every change
and publishes it on /diagnostics (`safety_checksum`); given on the command line,
`expected_safety_checksum` is quoted (`-p "expected_safety_checksum:='01234567'"`), since a
digest of digits alone would be read as an integer.

"""


def markdown_table(specs: Sequence[ParamSpec] = PARAMETERS) -> str:
    """Return a markdown table of parameters, generated from the contract."""
    rows = ['| name | type | default | unit | range | run time | description |',
            '|---|---|---|---|---|---|---|']
    for spec in specs:
        default = spec.default
        if isinstance(default, float):
            default = f'{default:.6g}'
        elif isinstance(default, list):
            default = '[' + ', '.join(f'{v:.6g}' if isinstance(v, float) else str(v)
                                      for v in default) + ']'
        elif isinstance(default, bool):
            default = str(default).lower()
        elif default == '':
            default = "''"
        desc = spec.description + (f' Frame: {spec.frame}.' if spec.frame else '')
        # a choice list's bars would split the cell
        valid = spec.range_text().replace('|', r'\|')
        when = 'read-only' if spec.read_only else (
            'yes' if spec.name in NOT_SAFETY else 'tuning: open')
        rows.append(f'| `{spec.name}` | {spec.kind} | {default} | {spec.unit} | {valid} | '
                    f'{when} | {desc} |')
    return '\n'.join(rows) + '\n'


def first_table() -> str:
    """Return the README's table of the parameters in :data:`FIRST`."""
    return markdown_table([SPECS[name] for name in FIRST])


def parameters_page() -> str:
    """Return ``docs/parameters.md``: the contract's prose and its full table."""
    return _PAGE + markdown_table()


if __name__ == '__main__':
    import sys

    print(first_table() if sys.argv[1:] == ['--first'] else parameters_page(), end='')
