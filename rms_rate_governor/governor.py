"""
The governor: from a joint configuration and a command, the governed twist, its limits and why.

Every output is the command's own direction (each of the translation and rotation parts keeps
its direction; the only change is a non-negative scale per part), at a speed that the paper's
estimator says the brakes can stop within the allowed travel, that no joint-rate limit and no
absolute cap forbids. When the governor cannot vouch for a speed the output is zero and the
reason says why.
"""

from dataclasses import dataclass, replace
import math
from typing import Optional, Sequence, Tuple

import numpy as np

from .model import ArmModel, ArmState
from .params import GovernorConfig
from .rate_limit import damped_pinv, Estimate, estimate
from .rigid_stop import delayed_speed, FloatingChain, predict_stop

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}
# Scales this close to 1 count as "not limited".
_UNLIMITED = 1.0 - 1e-9
_ZERO6 = np.zeros(6)


@dataclass(frozen=True)
class Allowed:
    """
    The fastest twist allowed along one direction.

    :param scale: largest ``k`` such that ``k * direction`` is allowed (0: none is)
    :param estimate: the estimator's numbers for the direction
    :param binding: which bound sets ``scale``: estimator, linear_cap, angular_cap, joint_rate
    :param reason: why nothing is allowed, when ``scale`` is 0
    """

    scale: float
    estimate: Optional[Estimate]
    binding: str
    reason: str


@dataclass(frozen=True)
class Governed:
    """
    One governed command.

    :param twist: output ``[v; w]``, command frame [m/s, rad/s]
    :param max_safe: fastest allowed twist along the output's direction [m/s, rad/s]
    :param level: OK, WARN (the command was reduced) or ERROR (zeroed: cannot vouch)
    :param reason: human-readable explanation
    :param scale: output / what the mode asked for (1 when not limited, 0 when zeroed)
    :param v_max: the estimator's safe translation speed along the command [m/s] (nan: none)
    :param w_max: the estimator's safe rotation speed about the command [rad/s] (nan: none)
    :param binding: the bound that set the allowed speed
    :param estimate: the estimator's numbers for the output's direction
    """

    twist: np.ndarray
    max_safe: np.ndarray
    level: int
    reason: str
    scale: float
    v_max: float = math.nan
    w_max: float = math.nan
    binding: str = ''
    estimate: Optional[Estimate] = None


def zero(level: int, reason: str) -> Governed:
    """Return a zero output with a level and reason."""
    return Governed(twist=_ZERO6.copy(), max_safe=_ZERO6.copy(), level=level, reason=reason,
                    scale=0.0 if level == ERROR else 1.0)


def _norm3(x: np.ndarray) -> float:
    return math.sqrt(float(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]))


def _parallel(a: np.ndarray, b: np.ndarray) -> bool:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return na > 0.0 and nb > 0.0 and float(a @ b) >= (1.0 - 1e-12) * na * nb


class Governor:
    """
    The rate governor's core: no ROS, numpy in, numpy out.

    :param arm: the arm's kinematics
    :param config: a validated parameter snapshot
    """

    def __init__(self, arm: ArmModel, config: GovernorConfig):
        self.arm = arm
        self.config = config
        self._chain = None
        self._chain_key = None

    def allowed(self, state: ArmState, jinv: np.ndarray, direction: np.ndarray) -> Allowed:
        """
        Return the largest multiple of ``direction`` that is allowed.

        :param state: kinematics at the configuration
        :param jinv: damped pseudo-inverse of ``state.jacobian``
        :param direction: a non-zero twist ``[v; w]`` [m/s, rad/s]
        """
        cfg = self.config
        est = estimate(state, direction, cfg.brake_torques, cfg.base, cfg.payload,
                       cfg.stop_distance, cfg.stop_angle, cfg.singularity_damping, jinv)
        if not (math.isfinite(est.residual) and np.all(np.isfinite(est.joint_rates))):
            return Allowed(0.0, est, 'estimator', 'non-finite joint rates (singular Jacobian)')
        if est.residual > cfg.direction_tolerance:
            return Allowed(0.0, est, 'estimator',
                           f'direction not reachable at this configuration (residual '
                           f'{est.residual:.3g} > {cfg.direction_tolerance:g}: singular)')
        v_norm, w_norm = _norm3(direction[:3]), _norm3(direction[3:])
        if cfg.estimator == 'rigid_stop':
            est, why = self._rigid_stop(state, direction, est, v_norm, w_norm)
        else:
            est, why = self._paper_scale(est, v_norm, w_norm)
        if why:
            return Allowed(0.0, est, 'estimator', why)
        bounds = [(est.scale_limit, 'estimator')]
        if v_norm > 0.0:
            bounds.append((cfg.max_linear_speed / v_norm, 'linear_cap'))
        if w_norm > 0.0:
            bounds.append((cfg.max_angular_speed / w_norm, 'angular_cap'))
        rates = np.abs(est.joint_rates)
        moving = rates > 0.0
        if np.any(moving):
            bounds.append((float(np.min(cfg.joint_rate_limits[moving] / rates[moving])),
                           'joint_rate'))
        scale, binding = min(bounds)
        return Allowed(scale, est, binding, '')

    def _paper_scale(self, est: Estimate, v_norm: float, w_norm: float):
        """Return the paper's estimate with its allowed scale (delay and margin), or why not."""
        cfg = self.config
        scales = []
        for norm, top, limit, what in (
                (v_norm, est.v_max, cfg.stop_distance,
                 f'translation along the command (F_max = {est.f_max:.4g} N)'),
                (w_norm, est.w_max, cfg.stop_angle,
                 f'rotation about the command (T_max = {est.t_max:.4g} N m)')):
            if norm == 0.0:
                continue
            if not top > 0.0:
                return est, f'the brakes cannot resist {what}'
            # the paper's travel grows as (speed / V_max)^2 limit
            scales.append(delayed_speed(limit * (norm / top) ** 2, limit, cfg.brake_delay, norm))
        return replace(est, scale_limit=cfg.speed_margin * min(scales)), ''

    def _rigid_stop(self, state: ArmState, direction: np.ndarray, est: Estimate,
                    v_norm: float, w_norm: float):
        """Return the ``rigid_stop`` estimate with its allowed scale, or why not."""
        cfg = self.config
        if self._chain is None or self._chain_key != (id(cfg.base), id(cfg.payload)):
            self._chain = FloatingChain(urdf_text(cfg), self.arm, cfg.base, cfg.payload)
            self._chain_key = (id(cfg.base), id(cfg.payload))
        h = self._chain.joint_inertia(state.q)
        stop = predict_stop(h, state.jacobian, cfg.brake_torques, est.joint_rates)
        if not stop.stopped:
            return replace(est, stop=stop), 'rigid_stop found no stop along the command'
        # in this model the travel grows exactly as the square of the speed
        scale = min(delayed_speed(stop.distance, cfg.stop_distance, cfg.brake_delay, v_norm),
                    delayed_speed(stop.angle, cfg.stop_angle, cfg.brake_delay, w_norm))
        if not math.isfinite(scale):
            return replace(est, stop=stop), 'rigid_stop predicts no motion along the command'
        scale *= cfg.speed_margin
        return replace(est, scale_limit=scale, stop=stop,
                       v_max=scale * v_norm if v_norm > 0.0 else math.nan,
                       w_max=scale * w_norm if w_norm > 0.0 else math.nan), ''

    def step(self, q: Optional[np.ndarray], command: Sequence[float],
             q_reason: str = '') -> Governed:
        """
        Govern one command.

        :param q: joint positions in ``joint_names`` order, or None when there is no valid
            joint state (``q_reason`` says why)
        :param command: ``[vx, vy, vz, wx, wy, wz]`` as received, command frame
        :param q_reason: why ``q`` is None
        """
        cmd = np.asarray(command, dtype=float)
        if cmd.shape != (6,) or not np.all(np.isfinite(cmd)):
            return zero(ERROR, 'non-finite command')
        if q is None:
            return zero(ERROR, q_reason or 'no joint state')
        q = np.asarray(q, dtype=float)
        if q.shape != (self.arm.n,) or not np.all(np.isfinite(q)):
            return zero(ERROR, 'non-finite joint state')
        cfg = self.config
        if cfg.mode == 'clip':
            intent = cmd
        else:
            u_lin = np.clip(cmd[:3] / cfg.linear_full_scale, -1.0, 1.0)
            u_ang = np.clip(cmd[3:] / cfg.angular_full_scale, -1.0, 1.0)
            intent = np.concatenate((u_lin * cfg.max_linear_speed, u_ang * cfg.max_angular_speed))
            stick = (u_lin, u_ang)
        if not np.any(intent):
            return zero(OK, 'no motion commanded')
        state = self.arm.state(q)
        if not np.all(np.isfinite(state.jacobian)):
            return zero(ERROR, 'non-finite Jacobian')
        jinv = damped_pinv(state.jacobian, cfg.singularity_damping)
        first = self.allowed(state, jinv, intent)
        if first.scale <= 0.0:
            return zero(ERROR, first.reason)
        if cfg.mode == 'clip':
            return self._finish(cmd, cmd, first, first, 'clipped' if first.scale < 1 else '')
        candidate, request, why = self._mode_candidate(stick, first.scale * intent)
        if not np.any(candidate):
            return zero(OK, 'no motion commanded')
        if _parallel(candidate, intent):
            # Same direction: the allowed multiple only changes with the length.
            ratio = float(np.linalg.norm(intent)) / float(np.linalg.norm(candidate))
            second = Allowed(first.scale * ratio, first.estimate, first.binding, first.reason)
        else:
            second = self.allowed(state, jinv, candidate)
        if second.scale <= 0.0:
            return zero(ERROR, second.reason)
        return self._finish(candidate, request, first, second, why)

    def _mode_candidate(self, stick: Tuple[np.ndarray, np.ndarray],
                        fastest: np.ndarray) -> Tuple[np.ndarray, np.ndarray, str]:
        """
        Return the mode's output before the final check, what it asked for, and a note.

        :param stick: the translation and rotation deflections, clipped to [-1, 1]
        :param fastest: the fastest allowed twist along the stick's direction; its two parts'
            lengths are each stick's maximum safe speed
        """
        cfg = self.config
        u_lin, u_ang = stick
        parts, asked, notes = [], [], []
        for u, top, nominal, label in (
                (u_lin, _norm3(fastest[:3]), cfg.nominal_linear_speed, 'linear'),
                (u_ang, _norm3(fastest[3:]), cfg.nominal_angular_speed, 'angular')):
            size = _norm3(u)
            if size == 0.0:
                parts.append(np.zeros(3))
                asked.append(np.zeros(3))
                continue
            deflection = float(np.max(np.abs(u)))
            if cfg.mode == 'proportional':
                part = u * (deflection * top / size)
                asked.append(part)
            elif deflection >= cfg.full_deflection_threshold:
                part = u * (top / size)
                asked.append(part)
                notes.append(f'{label} full deflection')
            else:
                part = u * nominal
                asked.append(part.copy())
                if _norm3(part) > top:
                    part = u * (top / size)
            parts.append(part)
        return np.concatenate(parts), np.concatenate(asked), ', '.join(notes)

    def _finish(self, candidate: np.ndarray, request: np.ndarray, first: Allowed,
                second: Allowed, note: str) -> Governed:
        """Apply the final allowed scale and fill in the status."""
        out = candidate * min(1.0, second.scale)
        max_safe = candidate * second.scale
        req = float(np.linalg.norm(request))
        scale = float(np.linalg.norm(out)) / req if req > 0.0 else 1.0
        limited = bool(np.any(np.abs(out) < np.abs(request) * _UNLIMITED - 1e-15))
        if limited:
            level = WARN
            reason = f'limited by {second.binding}'
        else:
            level = OK
            reason = 'within limits'
        if note:
            reason = f'{reason} ({note})'
        est = first.estimate
        return Governed(twist=out, max_safe=max_safe, level=level, reason=reason,
                        scale=scale, v_max=est.v_max, w_max=est.w_max,
                        binding=second.binding, estimate=second.estimate)


class JointStateMonitor:
    """
    The latest valid joint configuration and whether it is fresh.

    :param joint_names: the governed joints
    :param timeout: largest age of a joint state, by receipt time and by stamp [s]
    """

    def __init__(self, joint_names: Sequence[str], timeout: float):
        self.joint_names = tuple(joint_names)
        self.timeout = timeout
        self.q: Optional[np.ndarray] = None
        self.receipt = math.nan
        self.stamp: Optional[float] = None
        self._names: Tuple[str, ...] = ()
        self._index: Optional[np.ndarray] = None
        self._missing: Tuple[str, ...] = ()

    def _map(self, names: Sequence[str]):
        names = tuple(names)
        if names != self._names:
            self._names = names
            lookup = {n: i for i, n in enumerate(names)}
            self._missing = tuple(n for n in self.joint_names if n not in lookup)
            self._index = None if self._missing or len(lookup) != len(names) else np.array(
                [lookup[n] for n in self.joint_names])
        return self._index

    def update(self, names: Sequence[str], positions: Sequence[float], stamp: Optional[float],
               now: float) -> Optional[str]:
        """
        Offer one JointState; return None when accepted, else why it was dropped.

        :param names: joint names of the message
        :param positions: joint positions of the message
        :param stamp: header stamp [s], None when unset (zero)
        :param now: receipt time on the node's clock [s]
        """
        if len(names) != len(positions):
            return f'JointState has {len(names)} names but {len(positions)} positions'
        index = self._map(names)
        if index is None:
            if self._missing:
                return f'JointState lacks joints {list(self._missing)}'
            return 'JointState names a joint twice'
        q = np.asarray(positions, dtype=float)[index]
        if not np.all(np.isfinite(q)):
            bad = [n for n, v in zip(self.joint_names, q) if not math.isfinite(v)]
            return f'JointState has non-finite positions for {bad}'
        if stamp is not None and self.stamp is not None and stamp < self.stamp:
            return f'JointState stamp went backward by {self.stamp - stamp:.6f} s'
        self.q = q
        self.receipt = now
        self.stamp = stamp
        return None

    def latest(self, now: float) -> Tuple[Optional[np.ndarray], str]:
        """Return ``(q, '')`` when fresh, else ``(None, reason)``."""
        if self.q is None:
            return None, 'no joint state received yet'
        age = now - self.receipt
        if abs(age) > self.timeout:
            return None, (f'joint states stale: last received {age:.3f} s ago '
                          f'(timeout {self.timeout:g} s)')
        if self.stamp is not None:
            stamp_age = now - self.stamp
            if abs(stamp_age) > self.timeout:
                return None, (f'joint state stamp is {stamp_age:.3f} s old '
                              f'(timeout {self.timeout:g} s)')
        return self.q, ''


def urdf_text(config: GovernorConfig) -> str:
    """Return the URDF the configuration names: robot_description, urdf_file, or the SRMS."""
    from .model import load_urdf_text
    from .resources import data_path

    if config.robot_description:
        return config.robot_description
    return load_urdf_text(config.urdf_file or data_path('urdf', 'srms.urdf'))


def build_governor(config: GovernorConfig) -> Governor:
    """
    Return a governor for a configuration, loading its URDF.

    :raises rms_rate_governor.model.ModelError: when the URDF or names do not fit
    """
    arm = ArmModel(urdf_text(config), config.joint_names, config.base_frame, config.tool_frame,
                   config.command_frame)
    return Governor(arm, config)
