"""
The braking simulator: the governed speed as initial condition, the brakes on, the travel.

An independent check of the governor, on MuJoCo. The model comes from the same URDF (MuJoCo's
own URDF importer) and parameter files as the governor: the base body free-floating with its
mass properties, the arm's links with the URDF's, the payload attached at the tool frame with
its mass properties, zero gravity, no contacts. Each joint's brake is dry friction
(``frictionloss`` = brake torque) made Coulomb-hard: MuJoCo's hardest constraint impedance and
its Newton solver run to convergence (its default tolerance is relative to the base's huge
inertia and left some stops creeping for ever).

The initial state is the paper's frame F: the tool's twist relative to the base equals the
command and the total momentum is zero (the base velocity is solved from the mass matrix). The
brakes act from t = 0 (or after ``brake_delay``). A rigid run ends when every joint rate has
stayed below ``stop_rate``. Travel is measured as the paper did: the Euclidean distance of the
tool origin, relative to the base, from where it was at t = 0, and the eigen-angle of the
tool's attitude change relative to the base (both the largest over the whole run).

With ``compliance`` the run ends on a held-brake test instead. A brake holds when its dry
friction force is strictly inside its bound (below ``frictionloss``; a slipping brake's force
sits on the bound). The brake-side rates cannot be the test: MuJoCo's friction is regularized
(``friction_impedance`` d leaves 1e-4), so a held brake under a spring torque ``f`` creeps at
``(1 - d) timeconst f / (2 armature)`` (``timeconst`` MuJoCo's 0.02 s): 1e-7 rad/s per N m,
as measured. A spring still holding some hundred N m keeps its rotor at 1e-5 rad/s, and the
springs hold that for ever: the slowest modes ring with a damping ratio below 1e-3, and nothing
else dissipates. That ringing is physics, not a failure to stop, as long as every brake holds.
So the run ends once every brake has held for one period of the slowest spring mode with the
brakes held (from the mass matrix when the hold begins; at least ``compliance_hold``), the
window ``braked_stop`` also integrates after its last brake holds, and the travel counts the
ringing of that window. A brake that slips again inside it starts the window again: an
undamped link swinging about a held brake reaches its windup torque again at the far extreme,
so a spring wound near its slip torque slips a little at each extreme until the ringing has
lost enough energy.

Nothing here uses the governor's estimator; only the speed under test comes from the governor.

Layer: sim (the MuJoCo simulator; uses the core).
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence, Tuple

import mujoco
import numpy as np

from ..core.params import GovernorConfig
from ..core.scene import box_points, zone_distances


@dataclass(frozen=True)
class SimOptions:
    """
    Solver and stress settings.

    :param timestep: [s]; halving it changes the travel by less than 0.5 % (tested)
    :param friction_impedance: MuJoCo's constraint impedance of the brakes' dry friction
        (``solimp_friction`` d0 = d1); the largest, 0.9999, leaves 1e-4 of the soft
        friction's regularization, which with ``solver_tolerance`` 0 makes the friction
        Coulomb-hard without the no-slip pass. None: MuJoCo's soft default (0.9 to 0.95).
    :param solver_tolerance: MuJoCo's ``opt.tolerance``. 0: Newton iterates until it no
        longer improves, so it solves the friction exactly. MuJoCo's default 1e-8 is relative
        to the model's mean inertia (2e7 kg m^2 here, the base's): it ends the solve with the
        joints still creeping at 1e-6 to 2e-4 rad/s, and 15 of 200 random stops never came to
        rest that way.
    :param noslip_iterations: passes of MuJoCo's no-slip solver (Gauss-Seidel) after the main
        solve; 0: none, as the hard friction needs none
    :param noslip_tolerance: MuJoCo's ``opt.noslip_tolerance`` (relative, like
        ``solver_tolerance``)
    :param stop_rate: a rigid run ends when every joint rate is below this [rad/s] ...
    :param stop_hold: ... for this long [s]. Rigid runs are checked every 10 steps (the
        largest travel is reached at rest, where sampling loses nothing); runs with compliance
        or a delay every step.
    :param max_time: longest run [s]; a compliant run whose brakes all hold at ``max_time``
        finishes its hold window (at most one slowest spring period more)
    :param brake_delay: brakes engage this long after t = 0 [s]
    :param compliance: torsional stiffness between each brake and its link [N m/rad]; None:
        rigid. The brake side gets ``armature`` inertia, the spring a damping of
        ``compliance * compliance_damping_time``. The run then ends when every brake has held
        (its friction inside its bound, see the module) for one period of the slowest spring
        mode, and at least ``compliance_hold``: the links go on ringing on their springs, and
        the travel is the largest excursion until then, the ringing included.
    :param armature: rotor-side inertia of each joint with compliance [kg m^2]; the time step
        is cut to ``0.2 sqrt(armature / compliance)`` if that is smaller
    :param compliance_damping_time: stiffness-proportional damping of the springs [s]; the
        default 0.005 s gives a mode of angular frequency ``omega`` the damping ratio
        ``omega * compliance_damping_time / 2``: 6e-4 for the slowest at 1e5 N m/rad
    :param compliance_hold: the shortest time every brake must hold to end a compliant run
        [s]; the slowest spring period is used when it is longer (26 to 68 s for the paper's
        cases at 1e5 N m/rad, 2.6 to 6.8 s at 1e7, at their start configurations)
    :param record_period: record the joints every this long [s] into
        :attr:`SimResult.record`, from t = 0 to the run's end; None: no recording. It must be
        a whole number of the run's checks (10 time steps for a rigid run without delay, one
        step otherwise), so recording changes neither the stepping nor any result
    """

    timestep: float = 1e-3
    friction_impedance: Optional[float] = 0.9999
    solver_tolerance: float = 0.0
    noslip_iterations: int = 0
    noslip_tolerance: float = 1e-6
    stop_rate: float = 1e-6
    stop_hold: float = 0.05
    max_time: float = 120.0
    brake_delay: float = 0.0
    compliance: Optional[float] = None
    armature: float = 10.0
    compliance_damping_time: float = 0.005
    compliance_hold: float = 0.0
    record_period: Optional[float] = None


@dataclass(frozen=True)
class Recording:
    """
    The joints of one run sampled every ``record_period``.

    :param time: [s], from 0 (the brakes' command)
    :param position: joint positions, one row per sample, joint_names order [rad]; with
        compliance the link side (brake side plus spring windup)
    :param velocity: joint rates, the same way [rad/s]
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class SimResult:
    """
    One braked stop.

    :param travel: largest tool-origin distance from its start, relative to the base [m]
    :param angle: largest eigen-angle of the tool's attitude change relative to the base [rad]
    :param final_travel: the same at the end [m]
    :param final_angle: the same at the end [rad]
    :param stop_time: when the run ended [s]: rigid, ``stop_hold`` after the joints came to
        rest; compliant, one hold window after every brake held
    :param momentum: |total linear momentum| at t = 0 [kg m/s] (0 in frame F)
    :param stopped: False when ``max_time`` ran out first
    :param held_time: compliant: when every brake last began to hold [s]; None: rigid, or
        not held at the end
    :param rotor_motion: compliant: the largest brake-side excursion [rad] over the hold
        window, the regularized friction's creep (0 for a rigid run)
    :param record: the joints' time series with ``record_period``; None without
    :param clearance: with ``track_zones``, per keep-out zone (boxes, then half-spaces) the
        smallest signed distance of the tool origin and the payload box's corners from it over
        the run, sampled where the travel is [m]; () otherwise
    """

    travel: float
    angle: float
    final_travel: float
    final_angle: float
    stop_time: float
    momentum: float
    stopped: bool
    held_time: Optional[float] = None
    rotor_motion: float = 0.0
    record: Optional[Recording] = None
    clearance: Tuple[float, ...] = ()


def _rotation_angle(rot: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (float(np.trace(rot)) - 1.0) / 2.0)))


def _set_scalar(joint, name: str, value: float) -> None:
    """Set a joint attribute that newer MuJoCo versions hold as a coefficient array."""
    current = getattr(joint, name)
    if np.ndim(current):
        coefficients = np.zeros(np.shape(current))
        coefficients.flat[0] = value
        setattr(joint, name, coefficients)
    else:
        setattr(joint, name, value)


def _set_inertial(body, mass: float, com, inertia: np.ndarray) -> None:
    body.mass = float(mass)
    body.ipos = [float(x) for x in com]
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1],
                        inertia[0, 2], inertia[1, 2]]
    body.explicitinertial = True


class BrakeSim:
    """
    A MuJoCo model of base, arm and payload with braked joints.

    :param config: the governor's configuration (URDF, joints, frames, brakes, masses)
    :param urdf_xml: the URDF text
    :param options: solver and stress settings
    """

    def __init__(self, config: GovernorConfig, urdf_xml: str, options: SimOptions = SimOptions()):
        self.config = config
        self.options = options
        spec = mujoco.MjSpec.from_string(urdf_xml)
        spec.compiler.fusestatic = False
        spec.compiler.discardvisual = True
        spec.option.gravity = [0.0, 0.0, 0.0]
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        timestep = options.timestep
        if options.compliance is not None:
            # the springs' rotor-side mode is explicit in MuJoCo: keep omega dt <= 0.2
            timestep = min(timestep, 0.2 * math.sqrt(options.armature / options.compliance))
        self.timestep = timestep
        spec.option.timestep = timestep
        spec.option.noslip_iterations = options.noslip_iterations
        spec.option.noslip_tolerance = options.noslip_tolerance
        spec.option.tolerance = options.solver_tolerance
        base = spec.body(config.base_frame)
        if base is None or base.parent.name != 'world':
            raise ValueError(f'base_frame {config.base_frame!r} must be the URDF root link')
        base.add_freejoint()
        _set_inertial(base, config.base.mass, config.base.com, config.base.inertia)
        tool = spec.body(config.tool_frame)
        payload = tool.add_body(name='rms_payload')
        _set_inertial(payload, config.payload.mass, config.payload.com, config.payload.inertia)
        for name in {j.name for j in spec.joints} - set(config.joint_names) - {''}:
            raise ValueError(f'URDF joint {name!r} is not governed; the simulator needs every '
                             'moving joint in joint_names')
        for name, torque in zip(config.joint_names, config.brake_torques):
            joint = spec.joint(name)
            if joint is None:
                raise ValueError(f'joint {name!r} is not in the URDF')
            joint.limited = 0
            joint.frictionloss = float(torque)
            if options.friction_impedance is not None:
                hard = options.friction_impedance
                joint.solimp_friction = [hard, hard] + list(joint.solimp_friction[2:])
            if options.compliance is not None:
                # the brake side (rotor inertia, friction) in series with a spring to the link
                joint.armature = options.armature
                spring = joint.parent.add_joint(name=f'{name}_compliance',
                                                type=mujoco.mjtJoint.mjJNT_HINGE,
                                                axis=list(joint.axis), pos=list(joint.pos))
                _set_scalar(spring, 'stiffness', float(options.compliance))
                _set_scalar(spring, 'damping',
                            float(options.compliance) * options.compliance_damping_time)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.base_id = m.body(config.base_frame).id
        self.tool_id = m.body(config.tool_frame).id
        self.command_id = m.body(config.command_frame).id
        self.arm_dofs = np.array([m.jnt_dofadr[m.joint(n).id] for n in config.joint_names])
        self.arm_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in config.joint_names])
        self.friction = m.dof_frictionloss.copy()
        if options.compliance is not None:
            self.spring_dofs = np.array([m.jnt_dofadr[m.joint(f'{n}_compliance').id]
                                         for n in config.joint_names])
            # a brake of zero torque has no friction row: its rotor must be still instead
            self.free_rotors = self.arm_dofs[self.friction[self.arm_dofs] <= 0.0]

    def brakes_hold(self) -> bool:
        """
        Return whether every brake holds: its friction force strictly inside its bound.

        MuJoCo's force of a slipping brake equals ``frictionloss`` (its linear zone); a held
        one's is smaller (the quadratic zone). The forces are those of the last step's solve.
        Its ``efc_state`` is no guide: MuJoCo 4.0.1 reports a held brake as LINEARNEG or
        LINEARPOS.
        """
        d = self.data
        n = d.nefc
        rows = d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
        held = np.all(np.abs(d.efc_force[:n][rows]) < d.efc_frictionloss[:n][rows])
        return bool(held) and bool(np.all(np.abs(d.qvel[self.free_rotors])
                                          < self.options.stop_rate))

    def slowest_spring_period(self) -> float:
        """
        Return the period of the slowest spring mode at the current state, brakes held [s].

        The rotors held, the links and the free base move on the springs alone; the base
        eliminated at zero momentum, ``H = M_ss - M_sb M_bb^-1 M_bs`` over the springs'
        dofs, and ``1 / omega^2`` are the eigenvalues of ``K^-1/2 H K^-1/2``.
        """
        m, d = self.model, self.data
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        s, b = self.spring_dofs, np.arange(6)
        coupling = full[np.ix_(s, b)]
        h = full[np.ix_(s, s)] - coupling @ np.linalg.solve(full[np.ix_(b, b)], coupling.T)
        scale = 1.0 / math.sqrt(float(self.options.compliance))
        slowest = float(np.linalg.eigvalsh(scale * h * scale)[-1])
        return 2.0 * math.pi * math.sqrt(slowest)

    def _relative(self) -> Tuple[np.ndarray, np.ndarray]:
        d = self.data
        rot_b = d.xmat[self.base_id].reshape(3, 3)
        rel_p = rot_b.T @ (d.xpos[self.tool_id] - d.xpos[self.base_id])
        rel_r = rot_b.T @ d.xmat[self.tool_id].reshape(3, 3)
        return rel_p, rel_r

    def set_configuration(self, q: Sequence[float]) -> None:
        """Put the arm at ``q`` (joint_names order) at rest."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.arm_qpos] = np.asarray(q, dtype=float)
        mujoco.mj_forward(m, d)

    def tool_jacobian(self) -> np.ndarray:
        """Return the 6 x N Jacobian of the tool relative to the base, in command axes."""
        m, d = self.model, self.data
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacBody(m, d, jp, jr, self.tool_id)
        rot_c = d.xmat[self.command_id].reshape(3, 3)
        dofs = self.arm_dofs
        # with compliance the springs start unwound: the links move with the brake side
        return np.vstack((rot_c.T @ jp[:, dofs], rot_c.T @ jr[:, dofs]))

    def frame_f_velocity(self, twist: Sequence[float]) -> Tuple[np.ndarray, float]:
        """
        Return qvel for frame F: the tool's relative twist = ``twist``, total momentum zero.

        :returns: (qvel, |linear momentum| after the solve)
        """
        m, d = self.model, self.data
        jac = self.tool_jacobian()
        qdot, *_ = np.linalg.lstsq(jac, np.asarray(twist, dtype=float), rcond=None)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        qvel = np.zeros(m.nv)
        qvel[self.arm_dofs] = qdot
        # free joint: dofs 0..5; with the rest given, zero generalized momentum of the base's
        # dofs is zero total linear momentum and zero angular momentum
        rest = np.setdiff1d(np.arange(m.nv), np.arange(6))
        qvel[:6] = np.linalg.solve(full[:6, :6], -full[:6, rest] @ qvel[rest])
        momentum = np.linalg.norm((full @ qvel)[:3])
        return qvel, float(momentum)

    def run(self, q: Sequence[float], twist: Sequence[float],
            track_zones: bool = False) -> SimResult:
        """
        Start at ``q`` with the tool moving at ``twist`` relative to the base, brake, measure.

        :param q: joint positions [rad], joint_names order
        :param twist: ``[v; w]`` in the command frame [m/s, rad/s]
        :param track_zones: also measure the clearance of the tool origin and the payload
            box's corners from the keep-out zones (:attr:`SimResult.clearance`)
        """
        opts = self.options
        m, d = self.model, self.data
        self.set_configuration(q)
        qvel, momentum = self.frame_f_velocity(twist)
        d.qvel[:] = qvel
        m.dof_frictionloss[:] = 0.0 if opts.brake_delay > 0.0 else self.friction
        mujoco.mj_forward(m, d)
        p0, r0 = self._relative()
        points = box_points(self.config) if track_zones else None
        clearance = zone_distances(self.config, p0 + points @ r0.T) if track_zones else None
        travel = angle = 0.0
        rest_since = None
        steps_max = int(opts.max_time / self.timestep)
        watched = self.arm_dofs
        compliant = opts.compliance is not None
        hold = opts.stop_hold
        braking = opts.brake_delay <= 0.0
        stopped = False
        rotor_start = rotor_motion = None
        chunk = 1 if compliant or opts.brake_delay > 0.0 else 10
        every = self._record_every(chunk)
        samples = [self._joints()] if every else []
        steps = 0
        # a compliant run whose brakes hold at max_time finishes its window
        while steps < steps_max or (compliant and rest_since is not None):
            mujoco.mj_step(m, d, chunk)
            steps += chunk
            if every and (steps // chunk) % every == 0:
                samples.append(self._joints())
            if not braking and d.time >= opts.brake_delay - 1e-12:
                m.dof_frictionloss[:] = self.friction
                braking = True
            p, r = self._relative()
            travel = max(travel, float(np.linalg.norm(p - p0)))
            angle = max(angle, _rotation_angle(r0.T @ r))
            if track_zones:
                clearance = np.minimum(clearance, zone_distances(self.config, p + points @ r.T))
            if compliant:
                at_rest = braking and self.brakes_hold()
            else:
                at_rest = braking and np.max(np.abs(d.qvel[watched])) < opts.stop_rate
            if at_rest:
                if rest_since is None:
                    rest_since = d.time
                    if compliant:
                        hold = max(opts.stop_hold, opts.compliance_hold,
                                   self.slowest_spring_period())
                        rotor_start = d.qpos[self.arm_qpos].copy()
                        rotor_motion = 0.0
                elif d.time - rest_since >= hold:
                    stopped = True
                    break
                if compliant:
                    rotor_motion = max(rotor_motion, float(np.max(np.abs(
                        d.qpos[self.arm_qpos] - rotor_start))))
            else:
                rest_since = None
        p, r = self._relative()
        m.dof_frictionloss[:] = self.friction
        record = None
        if every:
            record = Recording(np.array([x[0] for x in samples]),
                               np.array([x[1] for x in samples]),
                               np.array([x[2] for x in samples]))
        return SimResult(travel=travel, angle=angle,
                         final_travel=float(np.linalg.norm(p - p0)),
                         final_angle=_rotation_angle(r0.T @ r), stop_time=float(d.time),
                         momentum=momentum, stopped=stopped,
                         held_time=rest_since if compliant and stopped else None,
                         rotor_motion=rotor_motion if stopped and rotor_motion else 0.0,
                         record=record,
                         clearance=tuple(clearance.tolist()) if track_zones else ())

    def _record_every(self, chunk: int) -> int:
        """Return after how many checks of :meth:`run` a sample is recorded (0: none)."""
        period = self.options.record_period
        if period is None:
            return 0
        checks = period / (chunk * self.timestep)
        every = int(round(checks))
        if every < 1 or abs(checks - every) > 1e-9 * checks:
            raise ValueError(f'record_period {period} s is not a whole number of the checks '
                             f'of a run ({chunk} steps of {self.timestep} s)')
        return every

    def _joints(self):
        """Return the time and the joints' positions and rates now (link side)."""
        d = self.data
        q = d.qpos[self.arm_qpos].copy()
        qdot = d.qvel[self.arm_dofs].copy()
        if self.options.compliance is not None:
            springs = self.spring_dofs
            q += d.qpos[[self.model.jnt_qposadr[self.model.dof_jntid[k]] for k in springs]]
            qdot += d.qvel[springs]
        return float(d.time), q, qdot

    def ratio(self, q, twist, distance_limit: float, angle_limit: float,
              measure: str = 'both') -> Tuple[float, SimResult]:
        """
        Return the travel as a fraction of its limit (the larger of the two), and the run.

        :param measure: ``distance``, ``angle`` or ``both``
        """
        result = self.run(q, twist)
        parts = []
        if measure in ('distance', 'both'):
            parts.append(result.travel / distance_limit)
        if measure in ('angle', 'both'):
            parts.append(result.angle / angle_limit)
        return max(parts), result

    def true_max(self, q, direction, distance_limit: float, angle_limit: float,
                 measure: str = 'both', guess: float = 0.0, rel_tol: float = 1e-3,
                 max_runs: int = 30) -> Tuple[float, int]:
        """
        Return the speed along ``direction`` at which the travel reaches its limit.

        Bisection between a speed that stays within the limit and one that does not. The
        bracket starts around the guess that ``travel ~ speed^2`` gives from one run.

        :param direction: a twist direction (its length is the unit of the result)
        :param guess: a first speed [multiples of ``direction``]; 0: one unit
        :returns: (speed [multiples of ``direction``], number of runs)
        """
        direction = np.asarray(direction, dtype=float)
        s0 = guess if guess > 0.0 else 1.0
        r0, _ = self.ratio(q, s0 * direction, distance_limit, angle_limit, measure)
        runs = 1
        if r0 <= 0.0:
            raise ValueError('no travel at all: the direction does not move the tool')
        centre = s0 / math.sqrt(r0)
        lo, hi = centre * 0.99, centre * 1.01
        r_lo, _ = self.ratio(q, lo * direction, distance_limit, angle_limit, measure)
        r_hi, _ = self.ratio(q, hi * direction, distance_limit, angle_limit, measure)
        runs += 2
        while r_lo > 1.0 and runs < max_runs:
            hi, lo = lo, lo * 0.9
            r_lo, _ = self.ratio(q, lo * direction, distance_limit, angle_limit, measure)
            runs += 1
        while r_hi <= 1.0 and runs < max_runs:
            lo, hi = hi, hi * 1.1
            r_hi, _ = self.ratio(q, hi * direction, distance_limit, angle_limit, measure)
            runs += 1
        while (hi - lo) > rel_tol * hi and runs < max_runs:
            mid = 0.5 * (lo + hi)
            r_mid, _ = self.ratio(q, mid * direction, distance_limit, angle_limit, measure)
            runs += 1
            if r_mid > 1.0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi), runs
