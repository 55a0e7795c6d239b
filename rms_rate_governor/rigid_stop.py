"""
The ``rigid_stop`` estimator: the braked stop of the whole free-floating chain, event by event.

The base, the arm's links and the payload form a free-floating rigid multibody with no external
forces; its total momentum is zero in the paper's frame F and stays zero. Eliminating the base
(a Schur complement of the floating-base mass matrix from pinocchio's CRBA) leaves a Lagrangian
system in the joints alone, ``H(q) qddot + c(q, qdot) = f``, with ``f_i = -tau_i sign(qdot_i)``
for a slipping joint and, for a stuck joint, whatever torque keeps it stuck up to ``tau_i``
(Coulomb). An event is a slipping joint reaching zero rate, where it sticks if its brake can hold
it or reverses otherwise; stuck joints slip again whenever the others load them beyond their
brakes.

Two models of the same stop:

- :func:`predict_stop`, ``H`` frozen and ``c`` left out: the accelerations are constant between
  events, the solution is exact event by event and the travel grows exactly with the square of
  the speed. It is the first guess.
- :func:`safe_scale`, ``H`` to first order in the stop's joint motion and the velocity-product
  terms ``c`` (which at the SRMS's governed speeds reach the size of the brake torques), in
  midpoint steps between events, with the travel measured by the exact kinematics at the end.
  Travel then no longer scales with the square of the speed, so the allowed speed is solved for
  by a secant iteration on the stop itself.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence, Tuple

import numpy as np
import pinocchio as pin

from .kernels import delayed_speed
from .mass import MassProperties
from .model import ArmModel, ModelError

_MAX_EVENTS = 64
# midpoint steps per predicted stop (the step is the linear stop time / this)
STEPS_PER_STOP = 32
# finite-difference step of dH/dq [rad]
_FD_STEP = 1e-5
# the secant iteration on the allowed speed: relative tolerance and most stop runs
_SPEED_TOL = 1e-3
_MAX_RUNS = 6


@dataclass(frozen=True)
class StopPrediction:
    """
    The predicted stop from unit speed along a direction.

    :param distance: largest tool-origin travel relative to the base [m per (unit speed)^2]
    :param angle: largest rotation of the tool relative to the base [rad per (unit speed)^2]
    :param time: stop time [s per unit speed]
    :param events: number of stick/slip events
    :param stopped: False when no stop was found (then nothing can be vouched for)
    """

    distance: float
    angle: float
    time: float
    events: int
    stopped: bool


def _inertia_at_frame(mass: MassProperties, placement: pin.SE3) -> pin.Inertia:
    """Return a body's inertia expressed in a joint frame, given the body frame's placement."""
    local = pin.Inertia(mass.mass, np.asarray(mass.com, dtype=float), mass.inertia)
    return placement.act(local)


class FloatingChain:
    """
    The free-floating base + arm + payload, in pinocchio, with the base eliminated.

    :param urdf_xml: the arm's URDF (the base frame must be its root link)
    :param arm: the governor's fixed-base model (for joint order and locked joints)
    :param base: the base body's mass properties (base frame)
    :param payload: the payload's mass properties (tool frame)
    """

    def __init__(self, urdf_xml: str, arm: ArmModel, base: MassProperties,
                 payload: MassProperties):
        full = pin.buildModelFromXML(urdf_xml, pin.JointModelFreeFlyer())
        names = list(arm.joint_names)
        locked = [full.getJointId(n) for n in list(full.names)[2:] if n not in names]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        base_frame = model.frames[model.getFrameId(arm.model.frames[arm.base_id].name)]
        if base_frame.parentJoint != 1:
            raise ModelError('rigid_stop needs the base frame to be the URDF root link')
        # the base body's mass properties join whatever the URDF fixes to the root link
        model.inertias[1] = model.inertias[1] + _inertia_at_frame(base, base_frame.placement)
        tool = model.frames[model.getFrameId(arm.model.frames[arm.tool_id].name)]
        model.inertias[tool.parentJoint] = model.inertias[tool.parentJoint] + \
            _inertia_at_frame(payload, tool.placement)
        self.model = model
        self.data = model.createData()
        self.idx_v = np.array([model.joints[model.getJointId(n)].idx_v for n in names],
                              dtype=np.int64)
        self.idx_q = [model.joints[model.getJointId(n)].idx_q for n in names]
        self.continuous = [model.joints[model.getJointId(n)].nq == 2 for n in names]

    def _configuration(self, q: Sequence[float]) -> np.ndarray:
        cfg = pin.neutral(self.model)
        for k, i in enumerate(self.idx_q):
            if self.continuous[k]:
                cfg[i], cfg[i + 1] = math.cos(q[k]), math.sin(q[k])
            else:
                cfg[i] = q[k]
        return cfg

    def joint_inertia(self, q: Sequence[float]) -> np.ndarray:
        """Return ``H = M_jj - M_jb M_bb^-1 M_bj`` at joint positions ``q`` [kg m^2]."""
        from . import stop_kernel

        mass = pin.crba(self.model, self.data, self._configuration(q))
        return stop_kernel.reduced_inertia(np.triu(mass) + np.triu(mass, 1).T, self.idx_v)

    def local_model(self, q: Sequence[float]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return ``H``, ``dH/dq_k`` and the Christoffel symbols at ``q`` (forward differences).

        :returns: ``(h, dh, gamma)``: see :func:`stop_kernel.local_model`
        """
        from . import stop_kernel

        q = np.asarray(q, dtype=float)
        n = len(self.idx_q)
        nv = self.model.nv
        masses = np.empty((n + 1, nv, nv))
        # the configuration itself, then each joint moved by the step (_configuration handles
        # continuous joints)
        for k, moved in enumerate([q] + [q + _FD_STEP * e for e in np.eye(n)]):
            masses[k] = pin.crba(self.model, self.data, self._configuration(moved))
        return stop_kernel.local_model(masses, self.idx_v, _FD_STEP)


def predict_stop(h: np.ndarray, jac: np.ndarray, tau: np.ndarray,
                 qdot0: np.ndarray) -> StopPrediction:
    """
    Integrate the braked stop from joint rates ``qdot0`` with ``H`` frozen, exactly.

    :param h: joint-space inertia with the base eliminated [kg m^2]
    :param jac: 6 x N Jacobian of the tool relative to the base (rows v; w)
    :param tau: brake slip torques [N m]
    :param qdot0: initial joint rates [rad/s]
    """
    from . import stop_kernel

    n = len(tau)
    zeros = np.zeros((n, n, n))
    distance, angle, time, events, stopped, _ = stop_kernel.braked_stop(
        np.asarray(h, dtype=float), zeros, zeros, np.asarray(jac, dtype=float),
        np.asarray(tau, dtype=float), np.asarray(qdot0, dtype=float), math.inf, _MAX_EVENTS)
    return StopPrediction(distance, angle, time, events, stopped)


@dataclass(frozen=True)
class SafeScale:
    """
    The allowed speed along a direction by the nonlinear stop, and the stop at that speed.

    :param scale: the largest scale of the unit joint rates whose stop stays within both limits
        (before the speed margin); 0 when none could be vouched for
    :param stop: the nonlinear stop at ``scale`` [m, rad, s] (not per unit speed)
    :param linear: the frozen-``H`` stop at unit scale, the first guess
    :param runs: nonlinear stop runs the iteration took
    :param reason: why nothing is allowed, when ``scale`` is 0
    """

    scale: float
    stop: Optional[StopPrediction]
    linear: StopPrediction
    runs: int
    reason: str = ''


def _end_angle(r0: np.ndarray, r1: np.ndarray) -> float:
    cos = 0.5 * (float(np.trace(r0.T @ r1)) - 1.0)
    return math.acos(max(-1.0, min(1.0, cos)))


def safe_scale(chain: FloatingChain, arm: ArmModel, q: np.ndarray, jac: np.ndarray,
               tau: np.ndarray, qdot_unit: np.ndarray, v_norm: float, w_norm: float,
               distance_limit: float, angle_limit: float, delay: float) -> SafeScale:
    """
    Return the largest scale of ``qdot_unit`` whose braked stop stays within both limits.

    The travel during the brake delay is ``scale * norm * delay`` (the tool keeps its speed).

    :param chain: the free-floating chain
    :param arm: the kinematics (exact travel at the end of each stop)
    :param q: joint positions [rad]
    :param jac: 6 x N Jacobian of the tool relative to the base at ``q``
    :param tau: brake slip torques [N m]
    :param qdot_unit: joint rates of the direction at unit scale [rad/s]
    :param v_norm: tool speed at unit scale [m/s]
    :param w_norm: tool rotation rate at unit scale [rad/s]
    """
    from . import stop_kernel

    h, dh, gamma = chain.local_model(q)
    linear = predict_stop(h, jac, tau, qdot_unit)
    if not linear.stopped:
        return SafeScale(0.0, None, linear, 0, 'rigid_stop found no stop along the command')
    if linear.distance <= 0.0 and linear.angle <= 0.0:
        return SafeScale(0.0, None, linear, 0, 'rigid_stop predicts no motion along the command')
    p0, r0 = arm.relative_pose(q)

    def allowed_for(travel: float, turn: float, scale: float) -> float:
        # the scale the stop at ``scale`` allows, were the travel ~ scale^2 from there on
        return min(delayed_speed(travel / scale ** 2, distance_limit, delay, v_norm),
                   delayed_speed(turn / scale ** 2, angle_limit, delay, w_norm))

    def run(scale: float):
        distance, angle, time, events, stopped, dq = stop_kernel.braked_stop(
            h, dh, gamma, jac, tau, scale * qdot_unit,
            scale * linear.time / STEPS_PER_STOP, 64 * STEPS_PER_STOP)
        if stopped and np.any(dq):
            # the exact kinematics at the end of the stop scale the path's excursions
            p1, r1 = arm.relative_pose(q + dq)
            moved = jac @ dq
            d_lin, a_lin = float(np.linalg.norm(moved[:3])), float(np.linalg.norm(moved[3:]))
            if d_lin > 0.0:
                distance *= float(np.linalg.norm(p1 - p0)) / d_lin
            if a_lin > 0.0:
                angle *= _end_angle(r0, r1) / a_lin
        return StopPrediction(distance, angle, time, events, stopped)

    scale = allowed_for(linear.distance, linear.angle, 1.0)
    history = []
    stop = None
    for runs in range(1, _MAX_RUNS + 1):
        stop = run(scale)
        if not stop.stopped:
            return SafeScale(0.0, stop, linear, runs,
                             'rigid_stop found no stop along the command (nonlinear model)')
        target = allowed_for(stop.distance, stop.angle, scale)
        history.append((scale, scale - target))
        if abs(scale - target) <= _SPEED_TOL * scale:
            return SafeScale(min(scale, target), stop, linear, runs)
        if len(history) >= 2 and history[-1][1] != history[-2][1]:
            # secant on g(s) = s - allowed(s), kept within a factor of two of the last step
            (s0, g0), (s1, g1) = history[-2], history[-1]
            guess = s1 - g1 * (s1 - s0) / (g1 - g0)
            scale = min(max(guess, 0.5 * target), 2.0 * target)
        else:
            scale = target
    # not converged: the smallest speed tried whose stop was inside, else the last target
    inside = [s for s, g in history if g <= 0.0]
    final = max(inside) if inside else min(scale, min(s - g for s, g in history))
    return SafeScale(final, stop, linear, _MAX_RUNS)
