"""
The payload rate limit of Ross and McDermott (Lockheed), section II of the paper.

For a commanded twist direction ``xi = [v; w]`` at a configuration with Jacobian ``J``:

1. joint-rate direction ``qdot = J^+ xi`` (damped least squares; exact inverse for a square,
   well-conditioned ``J``);
2. brake-torque vector ``B_i = -tau_i sign(qdot_i)``;
3. end-effector loads ``[F; T] = J^+T B``;
4. resisting magnitudes ``F_max = -F . v_hat`` and ``T_max = -T . w_hat``;
5. for a force ramping linearly from ``F_max`` to zero over ``t_end`` between two bodies of masses
   ``m1`` (base) and ``m2`` (payload) that must stop within ``d``:
   ``t_end = sqrt(3 d m1 m2 / ((m1 + m2) F_max))`` and
   ``V_max = (F_max t_end / 2) (1/m1 + 1/m2)``; likewise for rotation with the inertias of both
   bodies about the tool tip along ``w_hat`` and the stop angle.

The arithmetic is compiled, once, in :func:`kernels.paper_estimate`; here are its result type
and a call of it for one direction.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

from dataclasses import dataclass
import math

import numpy as np

from . import kernels
from .mass import MassProperties
from .model import ArmState

# A joint rate this small, relative to the largest, counts as zero in sign().
SIGN_ZERO_RELATIVE = 1e-9


# per-command results: plain slotted classes (a frozen dataclass costs microseconds)
@dataclass(slots=True)
class Estimate:
    """
    The estimator's numbers for one twist direction.

    :param joint_rates: ``J^+ xi`` for the twist as given [rad/s per unit of the twist]
    :param residual: ``|J qdot - xi| / |xi|``: 0 when the arm can move along ``xi``
    :param brake: brake-torque vector ``B`` [N m]
    :param wrench: ``[F; T] = J^+T B`` [N, N m]
    :param f_max: resisting force along ``v_hat`` [N] (nan when no translation is commanded)
    :param t_max: resisting torque about ``w_hat`` [N m] (nan when no rotation is commanded)
    :param inertia_base: base inertia about the tip along ``w_hat`` [kg m^2]
    :param inertia_payload: payload inertia about the tip along ``w_hat`` [kg m^2]
    :param t_end_linear: stop time of the translational ramp [s]
    :param t_end_angular: stop time of the rotational ramp [s]
    :param v_max: maximum safe translational speed along ``v_hat`` [m/s]
    :param w_max: maximum safe rotational speed about ``w_hat`` [rad/s]
    :param scale_limit: the largest multiple of the twist the estimator allows, both limits,
        brake delay and speed margin included (filled in by the governor)
    :param stop: the ``braked_stop`` integrated stop that vouches for the allowed scale (before
        the speed margin), when that estimator ran
    :param limit: the ``braked_stop`` limit that bound the scale: travel, angle, stop_time or
        zone <name>
    :param bound_by: the ``braked_stop`` parameter set of the declared tolerance box whose stop
        bound the speed ('nominal' with no tolerance declared)
    """

    joint_rates: np.ndarray
    residual: float
    brake: np.ndarray
    wrench: np.ndarray
    f_max: float
    t_max: float
    inertia_base: float
    inertia_payload: float
    t_end_linear: float
    t_end_angular: float
    v_max: float
    w_max: float
    scale_limit: float = math.nan
    stop: object = None
    bound_by: str = ''
    limit: str = ''


def estimate_of(qdot: np.ndarray, residual: float, brake: np.ndarray, wrench: np.ndarray,
                s: kernels.PaperScalars) -> Estimate:
    """Return the :class:`Estimate` of :func:`kernels.paper_estimate`'s results."""
    return Estimate(joint_rates=qdot, residual=residual, brake=brake, wrench=wrench,
                    f_max=s.f_max, t_max=s.t_max, inertia_base=s.inertia_base,
                    inertia_payload=s.inertia_payload, t_end_linear=s.t_end_linear,
                    t_end_angular=s.t_end_angular, v_max=s.v_max, w_max=s.w_max)


def paper_record(torques, base: MassProperties, payload: MassProperties, stop_distance: float,
                 stop_angle: float, joint_rate_limits) -> np.ndarray:
    """
    Return what :func:`kernels.paper_estimate` reads, as its record.

    :param torques: brake slip torque per joint [N m]
    :param base: base mass properties, base frame
    :param payload: payload mass properties, tool frame
    :param stop_distance: allowed tip travel [m]
    :param stop_angle: allowed rotation [rad]
    :param joint_rate_limits: per joint [rad/s] (inf: none)
    """
    torques = np.asarray(torques, dtype=float)
    record = np.zeros(1, kernels.paper_inputs_dtype(torques.size))
    for name, value in (('torques', torques), ('base_mass', base.mass), ('base_com', base.com),
                        ('base_inertia', base.inertia), ('payload_mass', payload.mass),
                        ('payload_com', payload.com), ('payload_inertia', payload.inertia),
                        ('stop_distance', stop_distance), ('stop_angle', stop_angle),
                        ('sign_zero', SIGN_ZERO_RELATIVE),
                        ('joint_rate_limits', joint_rate_limits)):
        record[name] = value
    return record


def estimate(state: ArmState, twist: np.ndarray, torques: np.ndarray, base: MassProperties,
             payload: MassProperties, stop_distance: float, stop_angle: float,
             damping: float, jinv: np.ndarray = None) -> Estimate:
    """
    Run the paper's estimator for the direction of ``twist`` (:func:`kernels.paper_estimate`).

    :param state: kinematics at the current configuration
    :param twist: ``[v; w]`` in the command frame [m/s, rad/s], not zero
    :param torques: brake slip torque per joint [N m]
    :param base: base (manipulating body) mass properties, base frame
    :param payload: payload mass properties, tool frame
    :param stop_distance: allowed tip travel [m]
    :param stop_angle: allowed rotation [rad]
    :param damping: damping of the pseudo-inverse
    :param jinv: the pseudo-inverse of ``state.jacobian`` when already known
    """
    jac = state.jacobian
    if jinv is None:
        jinv = kernels.damped_pinv(jac, damping)
    inputs = paper_record(torques, base, payload, stop_distance, stop_angle,
                          np.full(jac.shape[1], math.inf))
    return estimate_of(*kernels.paper_estimate(
        jac, jinv, np.asarray(twist, dtype=float), inputs, state.tip_in_base,
        state.rot_base_command, state.rot_tool_command))
