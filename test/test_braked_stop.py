"""braked_stop: the zero-momentum dynamics, the integrated stop, its error bound and tolerances."""

import math

import box_check
from helpers import chain_urdf, CONFIG_1, CONFIG_2, srms_governor
import numpy as np
import pinocchio as pin
import pytest

from rms_rate_governor.core import stop_kernel
from rms_rate_governor.core.braked_stop import BrakedStop, FloatingChain, limits_of
from rms_rate_governor.core.governor import build_governor, ERROR, OK, urdf_text
from rms_rate_governor.core.kernels import damped_pinv
from rms_rate_governor.core.mass import MassProperties
from rms_rate_governor.core.model import ArmModel
from rms_rate_governor.core.params import build_config
from rms_rate_governor.sim import campaign as sim_cli
from rms_rate_governor.sim.brake_sim import BrakeSim, SimOptions


def _pinocchio_reduction(chain, governor, q, qdot):
    """Return H and c of the zero-momentum chain from pinocchio's CRBA and RNEA."""
    cfg = governor.config
    model = pin.buildModelFromXML(urdf_text(cfg), pin.JointModelFreeFlyer())
    base = model.frames[model.getFrameId(cfg.base_frame)].placement
    tool = model.frames[model.getFrameId(cfg.tool_frame)]
    for joint, mass, placement in ((1, cfg.base, base), (tool.parentJoint, cfg.payload,
                                                         tool.placement)):
        body = pin.Inertia(mass.mass, np.asarray(mass.com, dtype=float), mass.inertia)
        model.inertias[joint] = model.inertias[joint] + placement.act(body)
    data = model.createData()
    idx = np.array([model.joints[model.getJointId(n)].idx_v for n in cfg.joint_names])
    config = pin.neutral(model)
    config[[model.joints[model.getJointId(n)].idx_q for n in cfg.joint_names]] = q
    m = pin.crba(model, data, config)
    m = np.triu(m) + np.triu(m, 1).T
    v = np.zeros(model.nv)
    v[idx] = qdot
    v[:6] = -np.linalg.solve(m[:6, :6], m[:6, idx] @ qdot)
    bias = pin.rnea(model, data, config, v, np.zeros(model.nv))
    coupling = np.linalg.solve(m[:6, :6], m[:6][:, idx])
    h = m[np.ix_(idx, idx)] - m[idx][:, :6] @ coupling
    c = bias[idx] - m[idx][:, :6] @ np.linalg.solve(m[:6, :6], bias[:6])
    return h, c


def test_reduced_dynamics_equal_pinocchios_free_floating_chain():
    governor = srms_governor()
    chain = FloatingChain(urdf_text(governor.config), governor.arm)
    bodies = chain.bodies(governor.config.base, governor.config.payload)
    rng = np.random.default_rng(4)
    for q in (CONFIG_1, CONFIG_2, rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6)):
        qdot = rng.normal(size=6) * 0.01
        h, c = chain.dynamics(bodies, q, qdot)
        h_ref, c_ref = _pinocchio_reduction(chain, governor, q, qdot)
        assert np.max(np.abs(h - h_ref)) <= 1e-12 * np.max(np.abs(h_ref))
        assert np.max(np.abs(c - c_ref)) <= 1e-9 * np.max(np.abs(c_ref))
        p, r = chain.tool_pose(q)
        p_ref, r_ref = governor.arm.relative_pose(q)
        assert np.max(np.abs(p - p_ref)) < 1e-12 and np.max(np.abs(r - r_ref)) < 1e-12


def _one_joint(tau, inertia_payload):
    """Return a one-joint arm on a base of 1e12 kg (fixed to 1e-12) with a payload inertia."""
    urdf = chain_urdf([('revolute', '0 0 1', '0 0 0')])
    arm = ArmModel(urdf, ['j0'], 'base', 'tool', 'base')
    chain = FloatingChain(urdf, arm)
    base = MassProperties.from_parameters('base', 1e12, [0.0, 0.0, 0.0],
                                          [1e12, 0.0, 0.0, 1e12, 0.0, 1e12])
    payload = MassProperties.from_parameters('payload', 1e-9, [0.0, 0.0, 0.0],
                                             [3.0, 0.0, 0.0, 3.0, 0.0, inertia_payload])
    return chain, chain.bodies(base, payload), np.array([tau])


def frozen(springs):
    """
    Return ``springs`` read-only, as the governor passes them (``GovernorConfig.springs``).

    numba compiles a kernel once per argument type, and a read-only array is another type: a
    writable one here would test a second machine code of the whole stop kernel, not the
    governor's, and compile it for about 70 s in a fresh clone.
    """
    springs.setflags(write=False)
    return springs


def test_one_joint_stops_as_by_hand():
    # I qddot = -tau: stops after I w / tau, having turned I w^2 / (2 tau); I = 0.1 (link) + 4.9
    chain, bodies, tau = _one_joint(20.0, 4.9)
    rate = 0.3
    distance, angle, time, events, status, _, _ = stop_kernel.braked_stop(
        chain.chain, bodies, np.zeros(1), np.array([rate]), tau, frozen(np.zeros((3, 1))),
        stop_kernel.StopSettings(0.0, 1.0, 1e-8, 1.0, 10000, math.inf, math.inf),
        stop_kernel.NO_ZONES)
    assert status == stop_kernel.STOPPED and events == 1
    assert time == pytest.approx(5.0 * rate / 20.0, rel=1e-9)
    assert angle == pytest.approx(5.0 * rate ** 2 / 40.0, rel=1e-9)


def _dp5_with_extension(a, y0, dt, x):
    """One Dormand-Prince step of y' = a y and its continuous extension at fraction x."""
    ks = np.zeros((8, y0.shape[0]))
    ks[0] = a @ y0
    for stage in range(5):
        trial = y0 + dt * sum(stop_kernel._DP_A[stage][j] * ks[j] for j in range(stage + 1))
        ks[stage + 1] = a @ trial
    y1 = y0 + dt * sum(stop_kernel._DP_B[j] * ks[j] for j in range(6))
    dense = np.zeros((6, y0.shape[0]))
    stop_kernel._dense_setup.py_func(y0, y1, ks, a @ y1, dt, dense)
    out = np.zeros(y0.shape[0])
    stop_kernel._dense_at.py_func(dense, x, out)
    return out, y1


def test_the_continuous_extension_is_the_step_at_its_ends_and_of_order_four_inside():
    # the events are cut on it: it must end at the step's own state, and its error inside the
    # step must fall as the fifth power of the step (order four), for a damped oscillator
    a = np.array([[0.0, 1.0], [-1.0, -0.1]])
    y0 = np.array([1.0, 0.0])
    values, vectors = np.linalg.eig(a)

    def exact(t):
        return (vectors @ np.diag(np.exp(values * t)) @ np.linalg.inv(vectors)).real @ y0

    for dt in (0.4, 0.2):
        start, _ = _dp5_with_extension(a, y0, dt, 0.0)
        end, y1 = _dp5_with_extension(a, y0, dt, 1.0)
        np.testing.assert_allclose(start, y0, rtol=0, atol=1e-15)
        np.testing.assert_allclose(end, y1, rtol=0, atol=1e-15)
    for x in (0.3, 0.5, 0.77):
        errors = [np.max(np.abs(_dp5_with_extension(a, y0, dt, x)[0] - exact(x * dt)))
                  for dt in (0.2, 0.1)]
        # 32 for order four; 20 leaves room for the next term
        assert errors[0] / errors[1] > 20.0, (x, errors)


def test_brake_delay_coasts_then_stops():
    chain, bodies, tau = _one_joint(20.0, 4.9)
    rate, delay = 0.3, 0.5
    _, angle, time, _, status, _, _ = stop_kernel.braked_stop(
        chain.chain, bodies, np.zeros(1), np.array([rate]), tau, frozen(np.zeros((3, 1))),
        stop_kernel.StopSettings(delay, 1.0, 1e-8, 1.0, 10000, math.inf, math.inf),
        stop_kernel.NO_ZONES)
    assert status == stop_kernel.STOPPED
    assert time == pytest.approx(delay + 5.0 * rate / 20.0, rel=1e-9)
    assert angle == pytest.approx(rate * delay + 5.0 * rate ** 2 / 40.0, rel=1e-9)


def test_a_spring_adds_its_wind_up_at_the_slip_torque_to_the_rigid_stop():
    # A spring k between brake and link: while the brake slips the spring carries the slip
    # torque, wound by tau / k, and its energy there, tau^2 / (2 k), comes out of the brake's
    # work; so the link's largest angle is the rigid stop plus tau / (2 k) (the ringing about
    # the held brake that follows swings no farther: asserted by the largest angle alone).
    chain, bodies, tau = _one_joint(20.0, 4.9)
    k, rate = 2000.0, 0.3
    rigid = 5.0 * rate ** 2 / 40.0
    _, angle, time, _, status, _, _ = stop_kernel.braked_stop(
        chain.chain, bodies, np.zeros(1), np.array([rate]), tau,
        frozen(np.array([[k], [0.0], [0.0]])),
        stop_kernel.StopSettings(0.0, 1.0, 1e-9, 1.0, 200000, math.inf, math.inf),
        stop_kernel.NO_ZONES)
    assert status == stop_kernel.STOPPED
    assert angle == pytest.approx(rigid + 20.0 / (2 * k), rel=1e-6)


def _one_joint_stop(tau, springs, rate, armature=0.0, tol=1e-9):
    chain, bodies, _ = _one_joint(tau, 4.9)
    bodies = bodies._replace(armature=np.array([armature]))
    return stop_kernel.braked_stop(
        chain.chain, bodies, np.zeros(1), np.array([rate]), np.array([tau]),
        frozen(np.array(springs, dtype=float).reshape(3, 1)),
        stop_kernel.StopSettings(0.0, 1.0, tol, 1.0, 200000, math.inf, math.inf),
        stop_kernel.NO_ZONES)


def test_a_brake_side_with_inertia_and_a_damper_tends_to_the_massless_spring():
    # the spring of the test above with a brake side of inertia J and a damper c: the brake
    # side now slips first (it turns with the link when the brakes engage) and the damper
    # takes some of the energy, so the stop is a little shorter; both effects vanish with J
    # and c (measured: J 1e-3, c 0.5: -0.42 %; J 1e-4, c 0.05: -0.042 %)
    k, rate = 2000.0, 0.3
    massless = 5.0 * rate ** 2 / 40.0 + 20.0 / (2 * k)
    far = _one_joint_stop(20.0, [k, 0.5, 1e-3], rate)
    near = _one_joint_stop(20.0, [k, 0.05, 1e-4], rate)
    assert far.status == near.status == stop_kernel.STOPPED
    assert far.angle == pytest.approx(massless, rel=6e-3) and far.angle < massless
    assert near.angle == pytest.approx(massless, rel=6e-4) and far.angle < near.angle


def test_a_spring_whose_brake_never_slips_rings_to_its_amplitude():
    # a brake far stronger than the spring can load it: the link rings about the held brake
    # side from the start, q(t) = (w / omega) sin(omega t) with omega^2 = k / I, and the stop
    # is proven over at once (the one mode's torque k w / omega stays below the brake's), its
    # rotation bounded by that amplitude: the largest the ringing ever reaches
    k, rate = 2000.0, 0.3
    stop = _one_joint_stop(1000.0, [k, 0.0, 0.0], rate)
    assert stop.status == stop_kernel.STOPPED and stop.time == 0.0 and stop.events == 0
    assert stop.angle == pytest.approx(rate * math.sqrt(5.0 / k), rel=1e-12)
    # a brake the mode's torque (30 N m) reaches is not proven over at once: it slips
    slipping = _one_joint_stop(29.0, [k, 0.0, 0.0], rate)
    assert slipping.status == stop_kernel.STOPPED and slipping.events > 0


def test_a_rigid_joints_rotor_inertia_adds_to_its_own():
    # joint_rotor_inertia on a rigid joint turns with it: I = 5 + J in the stop by hand, and
    # H gains J on the diagonal, nothing else
    rate, armature = 0.3, 2.5
    stop = _one_joint_stop(20.0, [0.0, 0.0, 0.0], rate, armature, 1e-8)
    assert stop.status == stop_kernel.STOPPED
    assert stop.angle == pytest.approx(7.5 * rate ** 2 / 40.0, rel=1e-9)
    governor = srms_governor()
    chain = FloatingChain(urdf_text(governor.config), governor.arm)
    plain = chain.bodies(governor.config.base, governor.config.payload)
    geared = chain.bodies(governor.config.base, governor.config.payload,
                          armature=np.arange(1.0, 7.0))
    q, qdot = np.array(CONFIG_2), np.full(6, 0.01)
    h0, c0 = chain.dynamics(plain, q, qdot)
    h1, c1 = chain.dynamics(geared, q, qdot)
    np.testing.assert_array_equal(h1 - h0, np.diag(np.arange(1.0, 7.0)))
    np.testing.assert_array_equal(c1, c0)


def test_without_damping_a_ringing_stop_is_not_vouched_for():
    # massless brake sides and undamped springs: along configuration 2 yaw the ringing's modes
    # could load the wrist pitch brake to over twice its slip torque together, and nothing
    # dissipates them, so no stop is proven over: zero, with why
    governor = srms_governor(estimator='braked_stop', joint_stiffness=[1e5])
    state = governor.arm.state(CONFIG_2)
    allowed = governor.allowed(state, damped_pinv(state.jacobian, 1e-6), np.eye(6)[5])
    assert allowed.scale == 0.0
    assert 'ringing after the brakes hold was not proven' in allowed.reason


# The fixed subset of the simulator campaigns: the paper's hardest cases for the paper estimator
# (configuration 2 yaw), and the random runs that put earlier estimators over their limits or
# zeroed them (random-144, 181, 65 and 140), and two that exposed integration errors during
# development (random-54, random-168). Within is strict: at rest and travel / limit <= 1.
_RANDOM = (144, 181, 65, 140, 54, 168)


@pytest.fixture(scope='module')
def random_subset():
    cases = sim_cli.random_cases(max(_RANDOM) + 1, 1, SimOptions(), False,
                                 {'estimator': 'braked_stop'})
    return [cases[i] for i in _RANDOM]


def _run(case):
    result = sim_cli.run_case(case)
    return result['ratio'], result['stopped'], result['allowed']


def test_random_subset_within_and_at_the_limit(random_subset):
    for case in random_subset:
        ratio, stopped, allowed = _run(case)
        # the speed moves; the stop ends at rest within the limit, and near it (travel grows
        # with the square of the speed: 0.98 of the travel is 0.99 of the speed)
        assert allowed > 0.0 and stopped, case['config']
        assert 0.98 <= ratio <= 1.0, (case['config'], ratio)


@pytest.mark.parametrize('q, axis', [(CONFIG_1, 0), (CONFIG_2, 5), (CONFIG_2, 2)])
def test_paper_cases_within_and_at_the_limit(q, axis):
    governor = srms_governor(estimator='braked_stop')
    sim = BrakeSim(governor.config, urdf_text(governor.config))
    state = governor.arm.state(q)
    direction = np.eye(6)[axis]
    allowed = governor.allowed(state, damped_pinv(state.jacobian, 1e-6), direction)
    assert allowed.reason == '' and allowed.estimate.bound_by == 'nominal'
    ratio, result = sim.ratio(q, allowed.estimate.scale_limit * direction,
                              governor.config.stop_distance, governor.config.stop_angle)
    assert result.stopped and 0.98 <= ratio <= 1.0


def test_brake_delay_in_the_simulator():
    # 0.2 s of coast before the brakes: the allowed speed drops and the stop stays inside
    governor = srms_governor(estimator='braked_stop', brake_delay=0.2)
    plain = srms_governor(estimator='braked_stop')
    sim = BrakeSim(governor.config, urdf_text(governor.config), SimOptions(brake_delay=0.2))
    state = governor.arm.state(CONFIG_1)
    jinv = damped_pinv(state.jacobian, 1e-6)
    direction = np.eye(6)[0]
    delayed = governor.allowed(state, jinv, direction).estimate.scale_limit
    assert delayed < plain.allowed(state, jinv, direction).estimate.scale_limit
    ratio, result = sim.ratio(CONFIG_1, delayed * direction, 0.6096, math.radians(10.0))
    assert result.stopped and 0.98 <= ratio <= 1.0


@pytest.mark.parametrize('q, axis', [(CONFIG_2, 1), (CONFIG_1, 0), (CONFIG_2, 5)])
def test_the_error_bound_covers_a_much_finer_integration(q, axis):
    # the vouched stop is the finer run plus its difference to the coarser one; a run with
    # every step limit a quarter and a local tolerance 4^5 times smaller (its error some
    # thousand times the finer run's below) must lie within that bound, travel, rotation,
    # time and each zone's closest distance alike
    governor = srms_governor(estimator='braked_stop')
    cfg = governor.config
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    qdot = damped_pinv(governor.arm.state(q).jacobian, 1e-6) @ np.eye(6)[axis]
    found = stopper.safe_scale(cfg, q, qdot)
    stop = found.stop
    assert found.scale > 0.0 and stop.stopped and stop.distance_error > 0.0
    pset = stopper.parameter_sets(cfg, qdot, q)[0]
    finest = stopper.run(pset, q, found.scale * qdot, cfg.springs, cfg.brake_delay,
                         stop.time, limits_of(cfg), 0.25, stopper.zones(cfg))
    assert finest.stopped
    for value, error, truth in ((stop.distance, stop.distance_error, finest.distance),
                                (stop.angle, stop.angle_error, finest.angle),
                                (stop.time, stop.time_error, finest.time)):
        assert abs(value - error - truth) <= error, (value, error, truth)
    # the zones' closest distances: the bound below the finer run's is below the finest's
    assert np.all(stop.clearance[1] <= finest.clearance[1] + 1e-12)
    assert stop.clearance.shape[1] == cfg.keepout_boxes.size // 6 + \
        cfg.keepout_half_spaces.size // 6


# Directions whose worst corner no single pass of flips finds (bench/box_corners.py --seed 3:
# random 10, 21, 24 and 46; before every corner was vouched for, the speed allowed along them at
# brakes +-20 % let a corner stop at 1.053, 1.020, 1.109 and 1.028 of the limits)
_BOX_CASES = {
    'config 1, x': (CONFIG_1, np.eye(6)[0]),
    'random 10': ([-0.10628321340322877, 0.905847003723955, -1.9610523431579905,
                   0.26925762278993215, -0.686589739210052, 1.7951204705961823],
                  [0.3919628451038753, 0.7227854832895632, -0.5691627826939742, 0.0, 0.0, 0.0]),
    'random 21': ([-2.8195470025698586, 1.6032053531816433, -1.8021208830433506,
                   -1.370008445403638, -1.3593507275619134, 4.462386150520653],
                  [0.0, 0.0, 0.0, -0.061683156642077415, 0.5530860656962228,
                   -0.8308375245012363]),
    'random 24': ([-2.6767057506919993, 2.201047554427366, -1.7868991945188384,
                   0.8545549032704978, -1.8733913923491474, -0.7976479951635076],
                  [-0.827995081907023, -0.016701479027746498, 0.5604865787296499, 0.0, 0.0,
                   0.0]),
    'random 46': ([2.0602146884503503, 0.8823673906463418, -1.4594661089819154,
                   -1.278416786878105, 0.31880579838592826, -6.923373747246323],
                  [0.5171729315305902, 0.5463221845552941, -0.6588355102412032, 0.0, 0.0, 0.0]),
}


@pytest.mark.parametrize('brakes', [0.1, 0.2])
def test_every_corner_of_the_tolerance_box_is_within_at_the_allowed_speed(brakes):
    # every corner (2^6 brakes x 2 payload masses, built here, not by the estimator) and points
    # inside the box, each by its own vouched stop at the allowed speed, with the zones of the
    # bundled config: none over its limits
    governor = srms_governor(estimator='braked_stop', brake_torque_tolerance=[brakes],
                             payload_mass_tolerance=0.05)
    cfg = governor.config
    assert cfg.keepout_boxes.size > 0
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    sets = box_check.corners(stopper, cfg)
    assert len(sets) == 128
    rng = np.random.default_rng(11)
    for name, (q, twist) in _BOX_CASES.items():
        q = np.asarray(q, dtype=float)
        qdot = damped_pinv(governor.arm.state(q).jacobian, 1e-6) @ np.asarray(twist)
        found = stopper.safe_scale(cfg, q, qdot)
        assert found.scale > 0.0, (name, found.reason)
        at = found.scale * qdot
        uses = box_check.uses(stopper, cfg, q, at, sets, found.stop.time)
        inside = box_check.uses(stopper, cfg, q, at, box_check.interior(stopper, cfg, rng, 4),
                                found.stop.time)
        assert np.max(uses) <= 1.0 and np.max(inside) <= 1.0, (name, np.max(uses))
        # the search is not conservative for nothing: some corner comes within 2 % of a limit
        assert np.max(uses) >= 0.98, (name, np.max(uses))
        # the corner the search names is one of the box's, and /diagnostics says it
        assert found.binding.startswith('brakes ') and 'payload mass' in found.binding
        assert set(found.binding.split()[1]) <= {'+', '-'}


def test_two_brakes_together_stop_longer_than_either_alone():
    # along random 46 at brakes +-20 %: from the weakest brakes, a strong wrist-pitch brake alone
    # shortens the stop and a strong wrist-yaw brake lengthens it, and both together lengthen it
    # more than the yaw brake alone: the worst corner, which one pass of flips in joint order
    # (keeping each that lengthens the stop) does not reach. The allowed speed keeps it within.
    governor = srms_governor(estimator='braked_stop', brake_torque_tolerance=[0.2],
                             payload_mass_tolerance=0.05)
    cfg = governor.config
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    q, twist = (np.asarray(x, dtype=float) for x in _BOX_CASES['random 46'])
    qdot = damped_pinv(governor.arm.state(q).jacobian, 1e-6) @ twist
    found = stopper.safe_scale(cfg, q, qdot)
    sets = dict(box_check.corners(stopper, cfg))
    heavy = ' payload +0.05 base +0 com +0,+0,+0'
    names = ['------', '---+--', '----+-', '---++-']
    uses = box_check.uses(stopper, cfg, q, found.scale * qdot,
                          [(n, sets[n + heavy]) for n in names], found.stop.time)
    weakest, pitch, yaw, both = uses
    assert pitch < weakest < yaw < both <= 1.0
    assert found.binding.startswith('brakes ---++- 20 %')


def test_the_motion_monitor_takes_the_corner_that_bound_the_command():
    # the monitor predicts the present motion's stop with the corner the command path found
    # worst, not the weakest brakes (along random 46 the two stop 3.6 % apart)
    governor = srms_governor(estimator='braked_stop', brake_torque_tolerance=[0.2],
                             payload_mass_tolerance=0.05, max_linear_speed=1.0)
    cfg = governor.config
    q, twist = (np.asarray(x, dtype=float) for x in _BOX_CASES['random 46'])
    state = governor.arm.state(q)
    jinv = damped_pinv(state.jacobian, 1e-6)
    allowed = governor.allowed(state, jinv, twist)
    assert allowed.binding == 'estimator'
    motion = jinv @ (allowed.scale * twist)
    margin = governor.stop_margin(q, motion)
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    sets = dict(box_check.corners(stopper, cfg))
    heavy = ' payload +0.05 base +0 com +0,+0,+0'
    bound = allowed.estimate.bound_by.split()[1]
    worst, weakest = box_check.uses(stopper, cfg, q, motion,
                                    [(n, sets[n + heavy]) for n in (bound, '------')],
                                    margin.stop_time_s)
    assert weakest < worst - 0.03
    assert margin.travel_use == pytest.approx(worst, abs=1e-3)
    assert margin.level == OK and worst <= 1.0


# directions whose speed each limit binds, with stop_time 20 s: config 1 x and config 2 yaw
# (stop_time), config 2 z and config 1 -z (travel), random 40 and 47 of bench/box_corners.py
# --seed 3 (the zones floor and starboard_sill)
_SLOWER_CASES = (
    (CONFIG_1, np.eye(6)[0]), (CONFIG_2, np.eye(6)[5]), (CONFIG_2, np.eye(6)[2]),
    (CONFIG_1, -np.eye(6)[2]),
    ([-1.860522927323593, 0.4460524128611276, -1.4263023113127795, -1.8666649101871153,
      1.0908097950927877, -6.426936671026442],
     [0.32720889618426113, 0.9221256089528893, 0.20644296929452535, 0.0, 0.0, 0.0]),
    ([-0.422698944979524, 1.3373137756048892, -2.2960252841409736, -0.0065121865809840696,
      -0.7552541725868829, -6.333080328488855],
     [0.0, 0.0, 0.0, 0.9531079427000474, 0.2388007016710573, -0.18590178709064112]))


def test_slower_is_safer_with_rigid_joints():
    # what the governor assumes of an output below the allowed speed (docs/algorithm.md): along
    # one direction, the stop's use of every limit (travel, angle, stop_time, the zones) grows
    # with the speed. Each fraction's own vouched stop, from its own joint rates.
    governor = srms_governor(estimator='braked_stop', stop_time=20.0)
    cfg = governor.config
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    limits = set()
    for q, twist in _SLOWER_CASES:
        q = np.asarray(q, dtype=float)
        qdot = damped_pinv(governor.arm.state(q).jacobian, 1e-6) @ np.asarray(twist)
        found = stopper.safe_scale(cfg, q, qdot)
        limits.add(found.limit.split()[0])
        uses = [stopper.within(cfg, q, f * found.scale * qdot)[0]
                for f in (0.05, 0.2, 0.4, 0.6, 0.8, 0.9, 0.95, 1.0)]
        assert all(u <= 1.0 for u in uses), uses
        assert all(b >= a for a, b in zip(uses, uses[1:])), uses
    assert limits == {'travel', 'stop_time', 'zone'}


def test_with_springs_a_slower_output_is_vouched_for_itself():
    # with joint springs slower is not always safer: along configuration 2 y at 1e5 N m/rad
    # (rotor 10 kg m^2, damping 500 N m s/rad), 0.3 of the speed the joint rates allow is
    # proven over only after 1.446 of a 60 s stop_time (its ringing slips brakes for longer),
    # where that speed itself is within. A command or a cap that slows the output to 0.3 gets
    # zero, with why; one that slows it to 0.8 (0.499 of the travel) is published.
    values = {'estimator': 'braked_stop', 'stop_time': 60.0, 'joint_stiffness': [1e5],
              'joint_rotor_inertia': [10.0], 'joint_damping': [500.0], 'mode': 'clip'}
    governor = srms_governor(**values)
    state = governor.arm.state(CONFIG_2)
    jinv = damped_pinv(state.jacobian, 1e-6)
    along = np.eye(6)[1]
    allowed = governor.allowed(state, jinv, along)
    assert allowed.binding == 'joint_rate'
    v_max = allowed.scale
    use, limit, _ = governor._stopper.within(governor.config, CONFIG_2,
                                             jinv @ (0.3 * v_max * along))
    assert use > 1.0 and limit == 'stop_time'

    def refused(out):
        # zero, saying that the slower stop overran stop_time
        assert out.level == ERROR and not np.any(out.twist)
        assert 'slower stop is not always shorter' in out.reason and 'stop_time' in out.reason

    full = governor.step(CONFIG_2, 2.0 * v_max * along)
    assert full.level != ERROR and full.twist[1] == pytest.approx(v_max, rel=1e-9)
    refused(governor.step(CONFIG_2, 0.3 * v_max * along))
    capped = srms_governor(max_linear_speed=0.3 * v_max, **values)
    refused(capped.step(CONFIG_2, 2.0 * v_max * along))
    fine = srms_governor(max_linear_speed=0.8 * v_max, **values)
    out = fine.step(CONFIG_2, 2.0 * v_max * along)
    assert out.level != ERROR and out.twist[1] == pytest.approx(0.8 * v_max, rel=1e-9)


def test_a_direction_at_any_length_gets_the_same_speed():
    # the replay checks recompute the safe speed along the output, whose length differs from
    # the command's: the same direction must take the same path
    governor = srms_governor(estimator='braked_stop')
    state = governor.arm.state(CONFIG_2)
    jinv = damped_pinv(state.jacobian, 1e-6)
    direction = np.array([0.3, -0.2, 0.1, 0.01, 0.0, -0.02])
    base = governor.allowed(state, jinv, direction)
    for factor in (1e-3, 0.37, 7.0):
        # a governor of its own each time: one governor answers a question asked again from
        # what it kept (below), and this is about the path a fresh search takes
        other = srms_governor(estimator='braked_stop').allowed(state, jinv, factor * direction)
        assert other.scale * factor == pytest.approx(base.scale, rel=1e-12)


def test_a_question_asked_again_is_answered_as_before_and_a_new_configuration_afresh():
    governor = srms_governor(estimator='braked_stop')
    cfg = governor.config
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    state = governor.arm.state(CONFIG_2)
    qdot = damped_pinv(state.jacobian, 1e-6) @ np.array([0.3, -0.2, 0.1, 0.01, 0.0, -0.02])
    first = stopper.safe_scale(cfg, CONFIG_2, qdot)
    assert first.scale > 0.0 and first.runs >= 2
    # the same joint positions and direction: the answer kept, to the last bit
    again = stopper.safe_scale(cfg, np.array(CONFIG_2), 2.0 * qdot)
    assert again.scale == first.scale / 2.0 and again.stop is first.stop
    # and what a fresh search finds
    fresh = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm)).safe_scale(cfg, CONFIG_2, qdot)
    assert fresh.scale == first.scale
    # a new configuration is searched again: stronger brakes allow more
    stronger = srms_governor(estimator='braked_stop',
                             brake_torques=list(1.5 * cfg.brake_torques)).config
    assert stopper.safe_scale(stronger, CONFIG_2, qdot).scale > 1.1 * first.scale
    # and a joint position one bit away is a new question
    nudged = np.array(CONFIG_2)
    nudged[0] = np.nextafter(nudged[0], 1.0)
    assert stopper.safe_scale(cfg, nudged, qdot).stop is not first.stop


def test_tolerances_are_validated():
    with pytest.raises(Exception, match='brake_torque_tolerance has 2 values'):
        build_config({'brake_torque_tolerance': [0.1, 0.2]})
    with pytest.raises(Exception, match='payload_mass_tolerance'):
        build_config({'payload_mass_tolerance': 1.5})
    cfg = build_config({'joint_stiffness': [1e5]})
    assert list(cfg.stiffness) == [1e5] * 6
    assert build_governor(cfg).config.estimator == 'braked_stop'
