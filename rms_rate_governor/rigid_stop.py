"""
The ``rigid_stop`` estimator: the braked stop of the whole free-floating chain, event by event.

The base, the arm's links and the payload form a free-floating rigid multibody with no external
forces; its total momentum is zero in the paper's frame F and stays zero. Eliminating the base
(a Schur complement of the floating-base mass matrix from pinocchio's CRBA) leaves the joint
space equation ``H(q) qddot = f``, with ``f_i = -tau_i sign(qdot_i)`` for a slipping joint and,
for a stuck joint, whatever torque keeps it stuck up to ``tau_i`` (Coulomb).

Over a stop the arm moves a little, so ``H`` is taken at the current configuration and the
velocity-product terms (second order in the small rates) are left out. Between events the
accelerations are then constant and the motion is exact: an event is a slipping joint reaching
zero rate, where it sticks if its brake can hold it or reverses otherwise, and stuck joints slip
again whenever the others load them beyond their brakes. In this model travel grows exactly with
the square of the initial speed, so one run at unit speed gives the travel for any speed.
"""

from dataclasses import dataclass
import itertools
import math
from typing import Sequence, Tuple

import numpy as np
import pinocchio as pin

from .mass import MassProperties
from .model import ArmModel, ModelError

_MAX_EVENTS = 64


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
        self.idx_v = np.array([model.joints[model.getJointId(n)].idx_v for n in names])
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
        mass = pin.crba(self.model, self.data, self._configuration(q))
        mass = np.triu(mass) + np.triu(mass, 1).T
        j = self.idx_v
        m_bj = mass[:6][:, j]
        return mass[np.ix_(j, j)] - m_bj.T @ np.linalg.solve(mass[:6, :6], m_bj)


def _accelerations(h: np.ndarray, tau: np.ndarray, slipping: np.ndarray,
                   signs: np.ndarray) -> np.ndarray:
    """Return the accelerations with the slipping joints braked and the others held."""
    acc = np.zeros(len(tau))
    s = np.flatnonzero(slipping)
    if s.size == len(tau):
        acc = np.linalg.solve(h, -tau * signs)
    elif s.size:
        acc[s] = np.linalg.solve(h[s][:, s], -tau[s] * signs[s])
    return acc


def _phase(h: np.ndarray, tau: np.ndarray, moving: np.ndarray,
           signs: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the accelerations of a phase and its slipping set and signs (Coulomb-consistent).

    Moving joints slip against their motion. For the joints at rest every stick/slip choice is
    tried, fewest slipping first: a choice holds when every stuck joint needs no more than its
    brake to stay stuck, and every joint that starts to slip accelerates the way it slips.
    """
    n = len(tau)
    rest = [i for i in range(n) if not moving[i]]
    tol = 1e-9 * max(float(np.max(tau)), 1.0)
    for count in range(len(rest) + 1):
        for chosen in itertools.combinations(rest, count):
            for chosen_signs in itertools.product((1.0, -1.0), repeat=count):
                slipping = moving.copy()
                trial = signs.copy()
                for i, sign in zip(chosen, chosen_signs):
                    slipping[i] = True
                    trial[i] = sign
                acc = _accelerations(h, tau, slipping, trial)
                holding = h @ acc
                if np.any(~slipping & (np.abs(holding) > tau + tol)):
                    continue
                if any(acc[i] * trial[i] <= 0.0 for i in chosen):
                    continue
                return acc, slipping, trial
    raise RuntimeError('no Coulomb-consistent stick-slip state')


def predict_stop(h: np.ndarray, jac: np.ndarray, tau: np.ndarray,
                 qdot0: np.ndarray) -> StopPrediction:
    """
    Integrate the braked stop from joint rates ``qdot0`` exactly, event by event.

    :param h: joint-space inertia with the base eliminated [kg m^2]
    :param jac: 6 x N Jacobian of the tool relative to the base (rows v; w)
    :param tau: brake slip torques [N m]
    :param qdot0: initial joint rates [rad/s]
    """
    n = len(tau)
    qdot = np.asarray(qdot0, dtype=float).copy()
    scale = float(np.max(np.abs(qdot))) if n else 0.0
    if scale == 0.0:
        return StopPrediction(0.0, 0.0, 0.0, 0, True)
    eps = 1e-12 * scale
    slipping = np.abs(qdot) > eps
    signs = np.sign(qdot)
    dq = np.zeros(n)
    t = 0.0
    distance = angle = 0.0
    for events in range(_MAX_EVENTS):
        acc, slipping, signs = _phase(h, tau, slipping, signs)
        if not np.any(slipping):
            return StopPrediction(distance, angle, t, events, True)
        # the next event: a slipping joint's rate reaching zero
        with np.errstate(divide='ignore', invalid='ignore'):
            times = np.where(slipping & (acc * signs < 0.0), -qdot / acc, np.inf)
        k = int(np.argmin(times))
        dt = float(times[k])
        if not math.isfinite(dt):
            return StopPrediction(distance, angle, t, events, False)
        # the largest excursion: at the phase's middle or end (the path is smooth and, but
        # for sharp reversals, monotonic within a phase)
        for step in (0.5 * dt, dt):
            motion = jac @ (dq + qdot * step + (0.5 * step * step) * acc)
            lin, ang = motion[:3], motion[3:]
            distance = max(distance, math.sqrt(float(lin @ lin)))
            angle = max(angle, math.sqrt(float(ang @ ang)))
        dq = dq + qdot * dt + (0.5 * dt * dt) * acc
        qdot = qdot + acc * dt
        t += dt
        qdot[k] = 0.0
        slipping[k] = False
        # joints that reached zero at the same time stop too
        close = slipping & (np.abs(qdot) <= eps)
        qdot[close] = 0.0
        slipping &= ~close
    return StopPrediction(distance, angle, t, _MAX_EVENTS, False)


def delayed_speed(unit_travel: float, limit: float, delay: float, speed_per_scale: float) -> float:
    """
    Return the largest scale ``s`` with ``s v t_d + D s^2 <= limit`` (closed form).

    :param unit_travel: ``D``, the braked travel at unit scale [m or rad]
    :param limit: allowed travel [m or rad]
    :param delay: brake delay ``t_d`` [s], during which the tool keeps its speed
    :param speed_per_scale: ``v``, the speed at unit scale [m/s or rad/s]
    """
    b = delay * speed_per_scale
    if unit_travel <= 0.0:
        return math.inf if b <= 0.0 else limit / b
    return (-b + math.sqrt(b * b + 4.0 * unit_travel * limit)) / (2.0 * unit_travel)
