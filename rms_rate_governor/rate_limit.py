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

Nothing here knows about ROS.
"""

from dataclasses import dataclass
import math

import numpy as np

from .mass import MassProperties, reduced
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


def damped_pinv(jac: np.ndarray, damping: float) -> np.ndarray:
    """
    Return the damped pseudo-inverse ``V diag(s / (s^2 + damping^2)) U^T`` of ``jac``.

    For a square, well-conditioned ``jac`` and small ``damping`` it is the inverse; for more
    joints than six it is the least-norm solution, for fewer the least-squares one.

    :param jac: m x n matrix
    :param damping: damping factor lambda [same units as ``jac``'s singular values]
    """
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    return (vt.T * (s / (s * s + damping * damping))) @ u.T


def brake_vector(torques: np.ndarray, joint_rates: np.ndarray) -> np.ndarray:
    """
    Return ``B = -tau * sign(qdot)``, with rates under ``SIGN_ZERO_RELATIVE`` of the largest as 0.

    :param torques: brake slip torque per joint [N m], >= 0
    :param joint_rates: joint-rate direction [rad/s]
    """
    scale = float(np.max(np.abs(joint_rates))) if joint_rates.size else 0.0
    signs = np.sign(joint_rates)
    signs[np.abs(joint_rates) <= SIGN_ZERO_RELATIVE * scale] = 0.0
    return -torques * signs


def ramp_stop_time(load: float, limit: float, inertia_1: float, inertia_2: float) -> float:
    """
    Return the paper's ``t_end = sqrt(3 d m1 m2 / ((m1 + m2) F))`` [s].

    :param load: resisting force [N] or torque [N m], > 0
    :param limit: allowed travel ``d`` [m] or angle [rad]
    :param inertia_1: base mass [kg] or inertia [kg m^2]
    :param inertia_2: payload mass [kg] or inertia [kg m^2]
    """
    return math.sqrt(3.0 * limit * inertia_1 * inertia_2 / ((inertia_1 + inertia_2) * load))


def ramp_safe_speed(load: float, limit: float, inertia_1: float, inertia_2: float) -> float:
    """
    Return the paper's ``V_max = (F t_end / 2)(1/m1 + 1/m2)``; 0 when the load does not resist.

    Equal to ``sqrt(0.75 d F / mu)`` with ``mu = m1 m2 / (m1 + m2)``.

    :param load: resisting force [N] or torque [N m]
    :param limit: allowed travel [m] or angle [rad]
    :param inertia_1: base mass [kg] or inertia [kg m^2]
    :param inertia_2: payload mass [kg] or inertia [kg m^2]
    """
    if not (math.isfinite(load) and load > 0.0):
        return 0.0
    t_end = ramp_stop_time(load, limit, inertia_1, inertia_2)
    return 0.5 * load * t_end * (1.0 / inertia_1 + 1.0 / inertia_2)


def estimate(state: ArmState, twist: np.ndarray, torques: np.ndarray, base: MassProperties,
             payload: MassProperties, stop_distance: float, stop_angle: float,
             damping: float, jinv: np.ndarray = None) -> Estimate:
    """
    Run the paper's estimator for the direction of ``twist``.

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
        jinv = damped_pinv(jac, damping)
    xi = np.asarray(twist, dtype=float)
    qdot = jinv @ xi
    norm = float(np.linalg.norm(xi))
    residual = float(np.linalg.norm(jac @ qdot - xi)) / norm
    brake = brake_vector(torques, qdot)
    wrench = jinv.T @ brake
    v, w = xi[:3], xi[3:]
    v_norm = float(np.linalg.norm(v))
    w_norm = float(np.linalg.norm(w))
    f_max = t_max = i_base = i_payload = t_lin = t_ang = math.nan
    v_max = w_max = math.nan
    if v_norm > 0.0:
        f_max = -float(wrench[:3] @ v) / v_norm
        mu_1, mu_2 = base.mass, payload.mass
        v_max = ramp_safe_speed(f_max, stop_distance, mu_1, mu_2)
        if v_max > 0.0:
            t_lin = ramp_stop_time(f_max, stop_distance, mu_1, mu_2)
    if w_norm > 0.0:
        w_hat = w / w_norm
        t_max = -float(wrench[3:] @ w_hat)
        axis_base = state.rot_base_command @ w_hat
        axis_tool = state.rot_tool_command @ w_hat
        i_base = base.inertia_about(state.tip_in_base, axis_base)
        i_payload = payload.inertia_about(np.zeros(3), axis_tool)
        if i_base > 0.0 and i_payload > 0.0:
            w_max = ramp_safe_speed(t_max, stop_angle, i_base, i_payload)
            if w_max > 0.0:
                t_ang = ramp_stop_time(t_max, stop_angle, i_base, i_payload)
        else:
            w_max = 0.0
    return Estimate(joint_rates=qdot, residual=residual, brake=brake, wrench=wrench,
                    f_max=f_max, t_max=t_max, inertia_base=i_base, inertia_payload=i_payload,
                    t_end_linear=t_lin, t_end_angular=t_ang, v_max=v_max, w_max=w_max)


def reduced_mass(base: MassProperties, payload: MassProperties) -> float:
    """Return ``m1 m2 / (m1 + m2)`` [kg]."""
    return reduced(base.mass, payload.mass)
