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

With ``compliance`` each brake acts on a brake side (``armature``, its rotor's inertia) joined
to its link by a damped spring, and the run ends only when it is proven over, by the rule
``braked_stop`` ends its stops by (see its ``_ringing``), here from MuJoCo's own state: every
brake holds, and the links' ringing on their springs about the held brake sides, linearised
there, can never load a brake to its slip torque again (the sum over the modes of each one's
amplitude of the spring's and damper's torque stays below it). The travel then counts what the
ringing can still add for ever after: the excursion with the springs unwound plus, joint by
joint, the tool's distance from the joint's axis times the largest windup the modes can add up
to (and for the angle, that windup). A brake holds when its dry friction force is strictly
inside its bound (below ``frictionloss``; a slipping brake's force sits on the bound). The
brake-side rates cannot be the test: MuJoCo's friction is regularized (``friction_impedance`` d
leaves 1e-4), so a held brake under a spring torque ``f`` creeps at ``(1 - d) timeconst f /
(2 armature)`` (``timeconst`` is set to twice the time step, the least MuJoCo takes, see
``friction_timeconst``). That creep dissipates, so MuJoCo's ringing dies sooner than the
estimator's, whose held brakes are exact.
A run whose ringing is not proven over by ``ringing_max_time`` has not stopped (and is not
within).

Nothing here uses the governor's estimator; only the speed under test comes from the governor.

Layer: sim (the MuJoCo simulator; uses the core).
"""

from dataclasses import dataclass, replace
import math
from typing import Optional, Sequence, Tuple, Union

import mujoco
import numpy as np

from ..core.params import GovernorConfig
from ..core.scene import box_points, zone_distances


@dataclass(frozen=True)
class SimOptions:
    """
    Solver and stress settings.

    :param timestep: [s], the first step of :meth:`BrakeSim.ratio`, which halves it until the
        result holds still (``step_tolerance``); a run (:meth:`BrakeSim.run`) takes it as it is
    :param friction_impedance: MuJoCo's constraint impedance of the brakes' dry friction
        (``solimp_friction`` d0 = d1); the largest, 0.9999, leaves 1e-4 of the soft
        friction's regularization, which with ``solver_tolerance`` 0 and
        ``friction_timeconst`` makes the friction Coulomb-hard without the no-slip pass. None:
        MuJoCo's soft default (0.9 to 0.95).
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
    :param max_time: longest rigid run [s]
    :param ringing_max_time: longest run with ``compliance`` [s]
    :param brake_delay: brakes engage this long after t = 0 [s]
    :param compliance: torsional stiffness between each brake and its link [N m/rad], one
        value for every joint or one per joint; None: rigid. The brake side gets ``armature``
        inertia, the spring ``joint_damping``. The run then ends when its ringing is proven
        over (see the module).
    :param armature: brake-side (rotor) inertia of each joint with compliance [kg m^2], one
        value or one per joint; the time step is cut to ``0.2 sqrt(armature / compliance)``
        (the smallest over the joints) if that is smaller
    :param joint_damping: the springs' damping [N m s/rad], one value or one per joint; None:
        ``compliance * compliance_damping_time``
    :param compliance_damping_time: stiffness-proportional damping of the springs [s] when
        ``joint_damping`` is None; the default 0.005 s gives a mode of angular frequency
        ``omega`` the damping ratio ``omega * compliance_damping_time / 2``: 6e-4 for the
        slowest at 1e5 N m/rad
    :param ringing_check: how often a run whose brakes all hold tests whether its ringing is
        over [s]
    :param friction_timeconst: the time constant of the brakes' regularized friction
        (MuJoCo's ``solref`` of the brake dofs) [s]; None: twice the time step, the least MuJoCo
        takes. A brake then gives its full slip torque unless less stops its joint within one
        step, as Coulomb's does. MuJoCo's default, 0.02 s, asks a slipping joint only for the
        deceleration ``v / 0.01 s``: a light joint that its brake could stop faster is braked
        with less than its slip torque (the unloaded SSRMS: the wrist roll at 0.81 rad/s got
        1169 of its 2300 N m, and the tool turned 0.1784 rad where Coulomb brakes turn it
        0.1731), and a held brake under a spring creeps five times faster (along random-93 at
        1e5 N m/rad, 0.6326 m of travel against 0.6318 m)
    :param step_tolerance: :meth:`BrakeSim.ratio` of a rigid run accepts a step when the run at
        half of it changes travel / limit by at most this (the finer run's error then is about
        as much, the simulator's being of first order in the step); 0: one run, no check. Hard
        brakes stopping light joints and many stick-slip transitions make the error grow:
        the unloaded SSRMS stopping at 2.6 rad/s of tool rotation, 3.3 % at 1 ms, 0.2 % at
        62.5 us; random-134 with 20 t, 5.6 % at 1 ms (``test_ssrms.py``)
    :param max_halvings: how often :meth:`BrakeSim.ratio` may halve the step; a run that has
        not held still by then has no verdict (its ratio is inf: not within)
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
    ringing_max_time: float = 1200.0
    brake_delay: float = 0.0
    compliance: Union[None, float, Tuple[float, ...]] = None
    armature: Union[float, Tuple[float, ...]] = 10.0
    joint_damping: Union[None, float, Tuple[float, ...]] = None
    compliance_damping_time: float = 0.005
    ringing_check: float = 0.5
    friction_timeconst: Optional[float] = None
    record_period: Optional[float] = None
    step_tolerance: float = 1e-3
    max_halvings: int = 6

    def springs(self, n: int) -> np.ndarray:
        """Return (3, n): each joint's stiffness, damping and brake-side inertia (compliance)."""
        stiffness = _per_joint(self.compliance, n)
        damping = stiffness * self.compliance_damping_time if self.joint_damping is None \
            else _per_joint(self.joint_damping, n)
        return np.vstack((stiffness, damping, _per_joint(self.armature, n)))


def _per_joint(value, n: int) -> np.ndarray:
    """Return one value for every joint, or the per-joint values, as an array of ``n``."""
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.size == 1:
        return np.full(n, float(values[0]))
    if values.size != n:
        raise ValueError(f'{values.size} values for {n} joints: give one or one per joint')
    return values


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
        not proven over
    :param rotor_motion: compliant: the largest brake-side excursion [rad] from that time
        on, the regularized friction's creep (0 for a rigid run)
    :param ringing_travel: compliant: the bound of the travel of the ringing for ever after
        the run's end [m] (counted in ``travel``); 0 otherwise
    :param ringing_angle: the same for the rotation [rad] (counted in ``angle``)
    :param record: the joints' time series with ``record_period``; None without
    :param clearance: with ``track_zones``, per keep-out zone (boxes, then half-spaces) the
        smallest signed distance of the tool origin and the payload box's corners from it over
        the run, sampled where the travel is [m]; () otherwise
    :param timestep: the run's time step [s]
    :param adequate_timestep: from :meth:`BrakeSim.ratio`: the largest step whose run agreed
        with this one, at half of it, to ``step_tolerance`` [s]; None otherwise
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
    ringing_travel: float = 0.0
    ringing_angle: float = 0.0
    timestep: float = 0.0
    adequate_timestep: Optional[float] = None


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


def _measured_limits(distance_limit: float, angle_limit: float,
                     measure: str) -> Tuple[float, float]:
    """Return the limits a run is judged against: inf for the one ``measure`` leaves out."""
    return (distance_limit if measure != 'angle' else math.inf,
            angle_limit if measure != 'distance' else math.inf)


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
        self._urdf = urdf_xml
        self._steps = {}
        spec = mujoco.MjSpec.from_string(urdf_xml)
        spec.compiler.fusestatic = False
        spec.compiler.discardvisual = True
        spec.option.gravity = [0.0, 0.0, 0.0]
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        timestep = options.timestep
        n = len(config.joint_names)
        self.springs = options.springs(n) if options.compliance is not None else None
        if self.springs is not None:
            if not (np.all(self.springs[0] > 0.0) and np.all(self.springs[2] > 0.0)):
                raise ValueError('compliance and armature must be > 0 on every joint')
            # the springs' rotor-side mode is explicit in MuJoCo: keep omega dt <= 0.2
            timestep = min(timestep, 0.2 * float(np.min(np.sqrt(self.springs[2] /
                                                                self.springs[0]))))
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
        for k, (name, torque) in enumerate(zip(config.joint_names, config.brake_torques)):
            joint = spec.joint(name)
            if joint is None:
                raise ValueError(f'joint {name!r} is not in the URDF')
            joint.limited = 0
            joint.frictionloss = float(torque)
            if options.friction_impedance is not None:
                hard = options.friction_impedance
                joint.solimp_friction = [hard, hard] + list(joint.solimp_friction[2:])
            if self.springs is not None:
                # the brake side (rotor inertia, friction) in series with a spring to the link
                joint.armature = float(self.springs[2, k])
                spring = joint.parent.add_joint(name=f'{name}_compliance',
                                                type=mujoco.mjtJoint.mjJNT_HINGE,
                                                axis=list(joint.axis), pos=list(joint.pos))
                _set_scalar(spring, 'stiffness', float(self.springs[0, k]))
                _set_scalar(spring, 'damping', float(self.springs[1, k]))
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.base_id = m.body(config.base_frame).id
        self.tool_id = m.body(config.tool_frame).id
        self.command_id = m.body(config.command_frame).id
        self.arm_dofs = np.array([m.jnt_dofadr[m.joint(n).id] for n in config.joint_names])
        self.arm_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in config.joint_names])
        self.friction = m.dof_frictionloss.copy()
        if self.springs is not None:
            self.spring_dofs = np.array([m.jnt_dofadr[m.joint(f'{n}_compliance').id]
                                         for n in config.joint_names])
            self.spring_qpos = np.array([m.jnt_qposadr[m.joint(f'{n}_compliance').id]
                                         for n in config.joint_names])
            self._still = mujoco.MjData(m)
            # no joint axis is farther from the tool's origin than the chain's offsets from
            # the innermost moving body out to the tool
            self._reach_out = 0.0
            body = self.tool_id
            while m.body_jntnum[m.body_parentid[body]] > 0 and body != self.base_id:
                self._reach_out += float(np.linalg.norm(m.body_pos[body]))
                body = m.body_parentid[body]
            self._reach_out += float(np.max(np.linalg.norm(m.jnt_pos, axis=1)))
        # the brakes' reference time constant, rigid or not: MuJoCo's friction row asks for the
        # deceleration -v / (timeconst / 2) and gives no more force than that takes, so with
        # its default (0.02 s) a light joint that its brake could stop within 10 ms is stopped
        # more softly than Coulomb (a 2.3 % longer rotation on the unloaded SSRMS)
        m.dof_solref[self.arm_dofs, 0] = options.friction_timeconst \
            if options.friction_timeconst is not None else 2.0 * timestep
        # how fast a held brake side may creep (brakes_hold); inf without springs
        self._creep = np.full(len(self.arm_dofs), np.inf)
        if self.springs is not None:
            impedance = options.friction_impedance if options.friction_impedance is not None \
                else 0.9
            self._creep = 2.0 * (1.0 - impedance) * m.dof_solref[self.arm_dofs, 0] * \
                self.friction[self.arm_dofs] / (2.0 * self.springs[2]) + options.stop_rate
            # a brake of zero torque has no friction row: its rotor must be still instead
            self.free_rotors = self.arm_dofs[self.friction[self.arm_dofs] <= 0.0]

    def brakes_hold(self) -> bool:
        """
        Return whether every brake holds: its friction force strictly inside its bound.

        MuJoCo's force of a slipping brake equals ``frictionloss`` (its linear zone); a held
        one's is smaller (the quadratic zone). The forces are those of the last step's solve.
        Its ``efc_state`` is no guide: MuJoCo 4.0.1 reports a held brake as LINEARNEG or
        LINEARPOS. Nor is the force alone: the regularized friction starts soft, inside its
        bound while a brake side still turns at the rate it had (its first steps after the
        brakes engage). So each brake side must also turn no faster than twice the creep of a
        held brake at its slip torque, ``(1 - d) timeconst tau / (2 armature)`` (module
        docstring), plus ``stop_rate``.
        """
        d = self.data
        n = d.nefc
        rows = d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
        held = np.all(np.abs(d.efc_force[:n][rows]) < d.efc_frictionloss[:n][rows])
        return bool(held) and bool(np.all(np.abs(d.qvel[self.free_rotors])
                                          < self.options.stop_rate)) and \
            bool(np.all(np.abs(d.qvel[self.arm_dofs]) <= self._creep))

    def ringing(self, p0: np.ndarray, r0: np.ndarray, points: Optional[np.ndarray] = None
                ) -> Optional[Tuple[float, float, Optional[np.ndarray]]]:
        """
        Return the bounds of the links' ringing for ever after, or None while it could slip.

        With every brake held: the brake sides still, the links and the free base move on the
        springs alone. The base eliminated at zero momentum, ``H = M_ss - M_sb M_bb^-1 M_bs``
        over the springs' dofs; the modes of ``H`` and ``K`` (unit modal mass) and each one's
        amplitude from the present windups and their rates. None when some brake's load, the
        sum over the modes of each one's amplitude of ``k s + c sdot``, reaches its friction.

        :param p0: the tool's start position relative to the base [m]
        :param r0: its start rotation relative to the base
        :param points: points rigid with the tool (tool frame, (k, 3)) whose lowest zone
            distances to return (None: none)
        :returns: ``(travel, angle, distances)``: the largest travel [m] and rotation [rad]
            the ringing can ever reach from the start, and per zone a lower bound of the
            points' distance for ever after (None without points)
        """
        m, d = self.model, self.data
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        s, b = self.spring_dofs, np.arange(6)
        coupling = full[np.ix_(s, b)]
        h = full[np.ix_(s, s)] - coupling @ np.linalg.solve(full[np.ix_(b, b)], coupling.T)
        stiffness, damping = self.springs[0], self.springs[1]
        low = np.linalg.cholesky(h)
        linv = np.linalg.inv(low)
        lam, vecs = np.linalg.eigh(linv @ np.diag(stiffness) @ linv.T)
        phi = linv.T @ vecs
        omega = np.sqrt(np.maximum(lam, 1e-300))
        disp = vecs.T @ (low.T @ d.qpos[self.spring_qpos])
        rate = vecs.T @ (low.T @ d.qvel[s])
        amp = np.hypot(disp, rate / omega)
        load = (np.abs(phi) * np.hypot(stiffness[:, None],
                                       damping[:, None] * omega[None, :])) @ amp
        if np.any(load >= self.friction[self.arm_dofs]):
            return None
        reach = np.abs(phi) @ amp
        # the springs unwound: the brake sides' configuration, where the links ring about
        still = self._still
        still.qpos[:] = d.qpos
        still.qpos[self.spring_qpos] = 0.0
        mujoco.mj_kinematics(m, still)
        mujoco.mj_comPos(m, still)
        rot_b = still.xmat[self.base_id].reshape(3, 3)
        p = rot_b.T @ (still.xpos[self.tool_id] - still.xpos[self.base_id])
        r = rot_b.T @ still.xmat[self.tool_id].reshape(3, 3)
        jp = self._jacobian(still.xpos[self.tool_id])
        levers = np.linalg.norm(jp, axis=0)
        away = p - p0
        joint_by_joint = float(np.linalg.norm(away)) + float(reach @ levers)
        # the modes' motions of the tool, along and across the way from the start, and the
        # kinematics' second-order remainder (see braked_stop's _ringing)
        moves = rot_b.T @ jp @ phi
        norm = float(np.linalg.norm(away))
        par = np.abs(away @ moves) / norm if norm > 0.0 else np.zeros(len(amp))
        perp = np.sqrt(np.maximum(np.sum(moves ** 2, axis=0) - par ** 2, 0.0))
        modal = math.hypot(norm + float(amp @ par), float(amp @ perp)) + \
            0.5 * self._reach_out * float(np.sum(reach)) ** 2
        travel = min(joint_by_joint, modal)
        angle = _rotation_angle(r0.T @ r) + float(np.sum(reach))
        distances = None
        if points is not None:
            distances = self._ringing_distances(still, rot_b, points, reach)
        return travel, angle, distances

    def _jacobian(self, point: np.ndarray) -> np.ndarray:
        """Return how ``point`` (world, on the tool) moves per unit rate of each spring."""
        m = self.model
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jac(m, self._still, jp, jr, point, self.tool_id)
        return jp[:, self.spring_dofs]

    def _levers(self, point: np.ndarray) -> np.ndarray:
        """Return each spring's distance from ``point`` (world) to its axis, in ``_still``."""
        return np.linalg.norm(self._jacobian(point), axis=0)

    def _ringing_distances(self, still, rot_b: np.ndarray, points: np.ndarray,
                           reach: np.ndarray) -> np.ndarray:
        """Return per zone the points' lowest distance the ringing can bring them to."""
        rot_t = still.xmat[self.tool_id].reshape(3, 3)
        lowest = None
        for local in points:
            world = still.xpos[self.tool_id] + rot_t @ local
            rel = rot_b.T @ (world - still.xpos[self.base_id])
            moved = float(reach @ self._levers(world))
            found = zone_distances(self.config, rel[None, :]) - moved
            lowest = found if lowest is None else np.minimum(lowest, found)
        return lowest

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
        # the joint rates that carry the twist as the governor resolves them (redundancy):
        # S (J S)^+ twist, S = rate_scale, the least-squares solution with no damping
        scale = self.config.rate_scale
        solved, *_ = np.linalg.lstsq(self.tool_jacobian() * scale,
                                     np.asarray(twist, dtype=float), rcond=None)
        qdot = scale * solved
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
            track_zones: bool = False,
            limits: Optional[Tuple[float, float]] = None) -> SimResult:
        """
        Start at ``q`` with the tool moving at ``twist`` relative to the base, brake, measure.

        :param q: joint positions [rad], joint_names order
        :param twist: ``[v; w]`` in the command frame [m/s, rad/s]
        :param track_zones: also measure the clearance of the tool origin and the payload
            box's corners from the keep-out zones (:attr:`SimResult.clearance`)
        :param limits: with springs and without ``track_zones``, the travel and rotation
            limits [m, rad]: a run whose ringing is proven over while its bound for ever after
            still exceeds them goes on, bounding again at every ``ringing_check``, and keeps
            the check whose travel and rotation (the largest so far, or the bound where it is
            larger: both hold from that check on) use least of the limits. The ringing's bound
            shrinks as it dies, so a run over its limits only by a bound taken early is judged
            by a later, tighter one (the run's end is then the last check)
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
        compliant = opts.compliance is not None
        steps_max = int((opts.ringing_max_time if compliant else opts.max_time) / self.timestep)
        watched = self.arm_dofs
        check = 0.0
        ringing = None
        hold = opts.stop_hold
        braking = opts.brake_delay <= 0.0
        stopped = False
        rotor_start = rotor_motion = None
        chunk = 1 if compliant or opts.brake_delay > 0.0 else 10
        every = self._record_every(chunk)
        samples = [self._joints()] if every else []
        steps = 0
        # with limits: the best (use of the limits, travel, angle) of the checks after the proof
        best = None
        while steps < steps_max:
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
                        rotor_start = d.qpos[self.arm_qpos].copy()
                        rotor_motion = 0.0
                        check = d.time
                elif not compliant and d.time - rest_since >= hold:
                    stopped = True
                    break
                if compliant:
                    rotor_motion = max(rotor_motion, float(np.max(np.abs(
                        d.qpos[self.arm_qpos] - rotor_start))))
                    if d.time >= check - 1e-12:
                        check = d.time + opts.ringing_check
                        ringing = self.ringing(p0, r0, points)
                        if ringing is not None and (limits is None or track_zones):
                            stopped = True
                            travel = max(travel, ringing[0])
                            angle = max(angle, ringing[1])
                            if track_zones:
                                clearance = np.minimum(clearance, ringing[2])
                            break
                        if ringing is not None:
                            stopped = True
                            bound = (max(travel, ringing[0]), max(angle, ringing[1]))
                            use = max(bound[0] / limits[0], bound[1] / limits[1])
                            if best is None or use < best[0]:
                                best = (use, bound[0], bound[1])
                            # done when within, or when the bound adds nothing to the sampled
                            if use <= 1.0 or (ringing[0] <= travel and ringing[1] <= angle):
                                break
            else:
                rest_since = None
        if best is not None:
            # what was sampled after the check chosen is within its bound unless a brake
            # slipped after all (then the samples show it)
            travel, angle = max(travel, best[1]), max(angle, best[2])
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
                         ringing_travel=ringing[0] if ringing else 0.0,
                         ringing_angle=ringing[1] if ringing else 0.0,
                         record=record,
                         clearance=tuple(clearance.tolist()) if track_zones else (),
                         timestep=self.timestep)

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

    def at_step(self, timestep: float) -> 'BrakeSim':
        """Return this simulator with another time step (built once, then kept)."""
        if timestep == self.timestep:
            return self
        if timestep not in self._steps:
            self._steps[timestep] = BrakeSim(self.config, self._urdf,
                                             replace(self.options, timestep=timestep))
        return self._steps[timestep]

    def ratio(self, q, twist, distance_limit: float, angle_limit: float,
              measure: str = 'both') -> Tuple[float, SimResult]:
        """
        Return the travel as a fraction of its limit (the larger of the two), and the run.

        A rigid run is made again at half the step until two agree to ``step_tolerance``; the
        finer one is returned (its ``adequate_timestep`` the coarser's step). With springs the
        step is the options' (the check would multiply runs of up to 1200 s of ringing).

        :param measure: ``distance``, ``angle`` or ``both``
        """
        limits = _measured_limits(distance_limit, angle_limit, measure)
        first, result = self._ratio_of(self.run(q, twist, limits=limits), distance_limit,
                                       angle_limit, measure)
        if self.springs is not None or self.options.step_tolerance <= 0.0:
            return first, result
        step = self.timestep
        for _ in range(self.options.max_halvings):
            finer, fine = self.at_step(0.5 * step)._ratio_of(
                self.at_step(0.5 * step).run(q, twist), distance_limit, angle_limit, measure)
            if abs(finer - first) <= self.options.step_tolerance and math.isfinite(finer):
                return finer, replace(fine, adequate_timestep=step)
            first, result, step = finer, fine, 0.5 * step
        return math.inf, result

    def _ratio_of(self, result: SimResult, distance_limit: float, angle_limit: float,
                  measure: str) -> Tuple[float, SimResult]:
        """Return a run's travel as a fraction of its limit (the larger of the two)."""
        if self.springs is not None and not result.stopped:
            # a ringing not proven over is not within, whatever it has travelled so far
            return math.inf, result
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
        _, first = self.ratio(q, s0 * direction, distance_limit, angle_limit, measure)
        # the bisection's runs are single runs at the step the first found adequate (its
        # finest if none was)
        sim = self.at_step(first.adequate_timestep or first.timestep)

        limits = _measured_limits(distance_limit, angle_limit, measure)

        def ratio_at(speed):
            return sim._ratio_of(sim.run(q, speed * direction, limits=limits), distance_limit,
                                 angle_limit, measure)[0]

        r0 = ratio_at(s0)
        runs = 1
        if r0 <= 0.0:
            raise ValueError('no travel at all: the direction does not move the tool')
        centre = s0 / math.sqrt(r0)
        lo, hi = centre * 0.99, centre * 1.01
        r_lo = ratio_at(lo)
        r_hi = ratio_at(hi)
        runs += 2
        while r_lo > 1.0 and runs < max_runs:
            hi, lo = lo, lo * 0.9
            r_lo = ratio_at(lo)
            runs += 1
        while r_hi <= 1.0 and runs < max_runs:
            lo, hi = hi, hi * 1.1
            r_hi = ratio_at(hi)
            runs += 1
        while (hi - lo) > rel_tol * hi and runs < max_runs:
            mid = 0.5 * (lo + hi)
            r_mid = ratio_at(mid)
            runs += 1
            if r_mid > 1.0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi), runs
