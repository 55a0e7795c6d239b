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

from . import kernels
from .model import ArmModel, ArmState
from .params import GovernorConfig
from .rate_limit import Estimate, SIGN_ZERO_RELATIVE
from .rigid_stop import delayed_speed, FloatingChain, safe_scale

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}
# Scales this close to 1 count as "not limited".
_UNLIMITED = 1.0 - 1e-9
_ZERO6 = np.zeros(6)


# per-command results: plain slotted classes (a frozen dataclass costs microseconds)
@dataclass(slots=True)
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


# per-command results: plain slotted classes (a frozen dataclass costs microseconds)
@dataclass(slots=True)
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

    def warm(self) -> None:
        """
        Govern a few commands so that the compiled kernels are loaded before the first real one.

        numba loads each kernel from its cache on first call (tens of ms each), and compiles it
        if the cache is cold (seconds); a node calls this before it subscribes.
        """
        lower = np.where(np.isfinite(self.arm.lower), self.arm.lower, -math.pi)
        upper = np.where(np.isfinite(self.arm.upper), self.arm.upper, math.pi)
        for q in (np.clip(np.zeros(self.arm.n), lower, upper), 0.5 * (lower + upper),
                  lower + 0.3 * (upper - lower)):
            for command in ((0.01, 0.0, 0.0, 0.0, 0.0, 0.0), (0.01, 0.005, 0.0, 0.0, 0.002, 0.0)):
                self.step(q, command)

    def allowed(self, state: ArmState, jinv: np.ndarray, direction: np.ndarray) -> Allowed:
        """
        Return the largest multiple of ``direction`` that is allowed.

        :param state: kinematics at the configuration
        :param jinv: damped pseudo-inverse of ``state.jacobian``
        :param direction: a non-zero twist ``[v; w]`` [m/s, rad/s]
        """
        cfg = self.config
        base, payload = cfg.base, cfg.payload
        qdot, residual, brake, wrench, x = kernels.paper_estimate(
            state.jacobian, jinv, direction, cfg.brake_torques, base.mass, base.com,
            base.inertia, payload.mass, payload.com, payload.inertia, state.rot_base_command,
            state.rot_tool_command, state.tip_in_base, cfg.stop_distance, cfg.stop_angle,
            SIGN_ZERO_RELATIVE, cfg.joint_rate_limits)
        f_max, t_max, i_base, i_payload, t_lin, t_ang, v_max, w_max, total, v_norm, w_norm, \
            rate_bound = x.tolist()
        paper = cfg.estimator != 'rigid_stop'
        scale_limit, why = self._paper_scale(x, v_norm, w_norm) if paper else (math.nan, '')
        est = Estimate(joint_rates=qdot, residual=residual, brake=brake, wrench=wrench,
                       f_max=f_max, t_max=t_max, inertia_base=i_base, inertia_payload=i_payload,
                       t_end_linear=t_lin, t_end_angular=t_ang, v_max=v_max, w_max=w_max,
                       scale_limit=scale_limit)
        if not (math.isfinite(residual) and math.isfinite(total)):
            return Allowed(0.0, est, 'estimator', 'non-finite joint rates (singular Jacobian)')
        if residual > cfg.direction_tolerance:
            return Allowed(0.0, est, 'estimator',
                           f'direction not reachable at this configuration (residual '
                           f'{residual:.3g} > {cfg.direction_tolerance:g}: singular)')
        if not paper:
            est, why = self._rigid_stop(state, direction, est, v_norm, w_norm)
        if why:
            return Allowed(0.0, est, 'estimator', why)
        if not (est.scale_limit >= 0.0 and math.isfinite(est.scale_limit)):
            return Allowed(0.0, est, 'estimator',
                           f'{cfg.estimator} gave no finite speed ({est.scale_limit!r})')
        scale, binding = est.scale_limit, 'estimator'
        if v_norm > 0.0 and cfg.max_linear_speed / v_norm < scale:
            scale, binding = cfg.max_linear_speed / v_norm, 'linear_cap'
        if w_norm > 0.0 and cfg.max_angular_speed / w_norm < scale:
            scale, binding = cfg.max_angular_speed / w_norm, 'angular_cap'
        if rate_bound < scale:
            scale, binding = rate_bound, 'joint_rate'
        return Allowed(scale, est, binding, '')

    def _paper_scale(self, x: np.ndarray, v_norm: float, w_norm: float) -> Tuple[float, str]:
        """
        Return the paper's allowed scale (delay and margin included), or why there is none.

        :param x: the scalars of :func:`kernels.paper_estimate`
        """
        cfg = self.config
        f_max, t_max, v_max, w_max = x[0], x[1], x[6], x[7]
        scale = math.inf
        if v_norm > 0.0:
            if not v_max > 0.0:
                return math.nan, ('the brakes cannot resist translation along the command '
                                  f'(F_max = {f_max:.4g} N)')
            # the paper's travel grows as (speed / V_max)^2 limit
            scale = delayed_speed(cfg.stop_distance * (v_norm / v_max) ** 2,
                                  cfg.stop_distance, cfg.brake_delay, v_norm)
        if w_norm > 0.0:
            if not w_max > 0.0:
                return math.nan, ('the brakes cannot resist rotation about the command '
                                  f'(T_max = {t_max:.4g} N m)')
            scale = min(scale, delayed_speed(cfg.stop_angle * (w_norm / w_max) ** 2,
                                             cfg.stop_angle, cfg.brake_delay, w_norm))
        return cfg.speed_margin * scale, ''

    def _rigid_stop(self, state: ArmState, direction: np.ndarray, est: Estimate,
                    v_norm: float, w_norm: float):
        """Return the ``rigid_stop`` estimate with its allowed scale, or why not."""
        cfg = self.config
        if self._chain is None or self._chain_key != (id(cfg.base), id(cfg.payload)):
            self._chain = FloatingChain(urdf_text(cfg), self.arm, cfg.base, cfg.payload)
            self._chain_key = (id(cfg.base), id(cfg.payload))
        found = safe_scale(self._chain, self.arm, state.q, state.jacobian, cfg.brake_torques,
                           est.joint_rates, v_norm, w_norm, cfg.stop_distance, cfg.stop_angle,
                           cfg.brake_delay)
        if found.reason:
            return replace(est, stop=found.stop), found.reason
        scale = found.scale * cfg.speed_margin
        return replace(est, scale_limit=scale, stop=found.stop,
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
        if cmd.shape != (6,) or not math.isfinite(cmd.sum()):
            return zero(ERROR, 'non-finite command')
        if q is None:
            return zero(ERROR, q_reason or 'no joint state')
        q = np.asarray(q, dtype=float)
        if q.shape != (self.arm.n,) or not math.isfinite(q.sum()):
            return zero(ERROR, 'non-finite joint state')
        cfg = self.config
        if cfg.mode == 'clip':
            intent = cmd
        else:
            stick, intent = kernels.stick_intent(cmd, cfg.linear_full_scale,
                                                 cfg.angular_full_scale, cfg.max_linear_speed,
                                                 cfg.max_angular_speed)
        if not intent.any():
            return zero(OK, 'no motion commanded')
        state = self.arm.state(q)
        if not math.isfinite(state.jacobian.sum()):
            return zero(ERROR, 'non-finite Jacobian')
        jinv = kernels.damped_pinv(state.jacobian, cfg.singularity_damping)
        first = self.allowed(state, jinv, intent)
        if first.scale <= 0.0:
            return zero(ERROR, first.reason)
        if cfg.mode == 'clip':
            return self._finish(cmd, cmd, first, first, 'clipped' if first.scale < 1 else '')
        candidate, request, why = self._mode_candidate(stick, first.scale * intent)
        if not candidate.any():
            return zero(OK, 'no motion commanded')
        ratio = kernels.parallel_ratio(candidate, intent)
        if ratio > 0.0:
            # Same direction: the allowed multiple only changes with the length.
            second = Allowed(first.scale * ratio, first.estimate, first.binding, first.reason)
        else:
            second = self.allowed(state, jinv, candidate)
        if second.scale <= 0.0:
            return zero(ERROR, second.reason)
        return self._finish(candidate, request, first, second, why)

    def _mode_candidate(self, stick: np.ndarray,
                        fastest: np.ndarray) -> Tuple[np.ndarray, np.ndarray, str]:
        """
        Return the mode's output before the final check, what it asked for, and a note.

        Each of the translation and rotation sticks keeps its direction. ``proportional``: the
        deflection times that part's maximum safe speed. ``full_deflection``: at or beyond the
        threshold the maximum safe speed, below it the nominal speed (never above the maximum).

        :param stick: the translation and rotation deflections, clipped to [-1, 1]
        :param fastest: the fastest allowed twist along the stick's direction; its two parts'
            lengths are each stick's maximum safe speed
        """
        cfg = self.config
        mode = kernels.PROPORTIONAL if cfg.mode == 'proportional' else kernels.FULL_DEFLECTION
        candidate, asked, full = kernels.mode_candidate(
            stick, fastest, mode, cfg.full_deflection_threshold, cfg.nominal_linear_speed,
            cfg.nominal_angular_speed)
        notes = [f'{label} full deflection' for bit, label in ((1, 'linear'), (2, 'angular'))
                 if full & bit]
        return candidate, asked, ', '.join(notes)

    def _finish(self, candidate: np.ndarray, request: np.ndarray, first: Allowed,
                second: Allowed, note: str) -> Governed:
        """Apply the final allowed scale and fill in the status."""
        out, max_safe, scale, limited = kernels.finish(candidate, request, second.scale,
                                                       _UNLIMITED)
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
