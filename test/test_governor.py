"""Governor modes, safety properties and fail-safes, on the bundled SRMS."""

import collections
import itertools
import math

import helpers
from helpers import chain_urdf, CONFIG_1, CONFIG_2, random_reachable, SRMS_JOINTS
import numpy as np
import pytest

from rms_rate_governor.core import kernels
from rms_rate_governor.core.governor import ERROR, JointStateMonitor, OK, WARN


UNIT_X = np.array([1.0, 0, 0, 0, 0, 0])


def srms_governor(**overrides):
    """
    Return the bundled SRMS governor with the paper's estimator unless told otherwise.

    The worked examples and the square-root scalings are the paper's law in closed form; the
    properties every estimator must have are parametrized over both.
    """
    overrides.setdefault('estimator', 'paper')
    return helpers.srms_governor(**overrides)


def allowed_along(gov, q, twist):
    state = gov.arm.state(q)
    return gov.allowed(state, kernels.damped_pinv(state.jacobian, gov.config.singularity_damping),
                       np.asarray(twist, dtype=float))


def parallel_part(out, cmd):
    """Every part of the output is a non-negative multiple of the command's part."""
    for a, b in ((out[:3], cmd[:3]), (out[3:], cmd[3:])):
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na == 0.0:
            continue
        assert nb > 0.0
        assert float(a @ b) == pytest.approx(na * nb, rel=1e-9)


def test_proportional_worked_example():
    gov = srms_governor(mode='proportional')
    safe = allowed_along(gov, CONFIG_1, UNIT_X).scale       # 0.0762 m/s (0.250 ft/s)
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])          # half deflection
    assert safe == pytest.approx(0.250 * 0.3048, rel=0.01)
    np.testing.assert_allclose(out.twist, [0.5 * safe, 0, 0, 0, 0, 0], rtol=1e-9)
    np.testing.assert_allclose(out.max_safe, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert out.level == OK
    # Diagonal stick (0.3, 0.6): ||u||_inf = 0.6 of the safe speed along (1, 2, 0)/sqrt 5.
    out = gov.step(CONFIG_1, [0.3, 0.6, 0, 0, 0, 0])
    diag_safe = allowed_along(gov, CONFIG_1, [1.0, 2.0, 0, 0, 0, 0]).scale * math.sqrt(5.0)
    assert np.linalg.norm(out.twist[:3]) == pytest.approx(0.6 * diag_safe, rel=1e-9)
    parallel_part(out.twist, np.array([0.3, 0.6, 0, 0, 0, 0]))


def test_full_deflection_worked_example():
    gov = srms_governor(mode='full_deflection')
    nominal = gov.config.nominal_linear_speed                # 0.153 ft/s, the old limit
    safe = allowed_along(gov, CONFIG_1, UNIT_X).scale
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(out.twist, [0.5 * nominal, 0, 0, 0, 0, 0], rtol=1e-12)
    out = gov.step(CONFIG_1, [0.97, 0, 0, 0, 0, 0])          # below the 0.98 threshold
    np.testing.assert_allclose(out.twist[0], 0.97 * nominal, rtol=1e-12)
    out = gov.step(CONFIG_1, [0.99, 0, 0, 0, 0, 0])          # full deflection: the safe max
    np.testing.assert_allclose(out.twist, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert 'full deflection' in out.reason
    # A nominal limit above the safe speed is cut to the safe speed (WARN).
    gov = srms_governor(mode='full_deflection', nominal_linear_speed=1.0)
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    assert out.twist[0] == pytest.approx(safe, rel=1e-9) and out.level == WARN


def test_clip_worked_example():
    gov = srms_governor(mode='clip')
    safe = allowed_along(gov, CONFIG_1, UNIT_X).scale
    slow = gov.step(CONFIG_1, [0.5 * safe, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(slow.twist, [0.5 * safe, 0, 0, 0, 0, 0], rtol=1e-12)
    assert slow.level == OK and slow.scale == pytest.approx(1.0)
    # 0.2 m/s in x and 0.01 rad/s in yaw, together: one scale keeps the direction.
    cmd = np.array([0.2, 0, 0, 0, 0, 0.01])
    fast = gov.step(CONFIG_1, cmd)
    k = allowed_along(gov, CONFIG_1, cmd).scale
    assert k < 1.0 and fast.level == WARN
    np.testing.assert_allclose(fast.twist, k * cmd, rtol=1e-12)


@pytest.mark.parametrize('estimator', ['paper', 'braked_stop'])
@pytest.mark.parametrize('mode', ['proportional', 'full_deflection', 'clip'])
def test_output_keeps_direction_and_never_exceeds_the_safe_speed(mode, estimator):
    gov = srms_governor(mode=mode, estimator=estimator)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(150):
        q = random_reachable(gov.arm, rng)
        cmd = rng.normal(size=6) * rng.choice([0.0, 1.0], size=6)
        cmd[:3] *= 0.1 if mode == 'clip' else 1.0
        cmd[3:] *= 0.02 if mode == 'clip' else 1.0
        out = gov.step(q, cmd)
        if out.level == ERROR or not np.any(out.twist):
            continue
        if mode != 'clip':
            # The stick's deflection is clipped per axis to [-1, 1] first.
            cmd = np.concatenate((np.clip(cmd[:3] / gov.config.linear_full_scale, -1, 1),
                                  np.clip(cmd[3:] / gov.config.angular_full_scale, -1, 1)))
        parallel_part(out.twist, cmd)
        # The output is allowed along its own direction: the scale that reaches the safe
        # speed (estimator, caps, joint rates) is at least 1, to 1e-9; 1e-7 where a keep-out
        # zone of the bundled bay binds: its clearance bound holds the length of the step cut
        # at each stick/slip event, which is located to 1e-14 of the step (a held joint's
        # load to 1e-6 of its scale), so a direction rounded differently can move it by more
        # than its last bits
        tol = 1e-7 if out.estimate and out.estimate.limit.startswith('zone') else 1e-9
        assert allowed_along(gov, q, out.twist).scale >= 1.0 - tol
        # ... and max_safe is the fastest allowed twist along it.
        assert allowed_along(gov, q, out.max_safe).scale == pytest.approx(1.0, rel=tol)
        checked += 1
    assert checked > 60


@pytest.mark.parametrize('factor', [0.25, 4.0])
def test_safe_speed_scales_as_the_square_root_of_brakes_and_stop_distance(factor):
    base = srms_governor()
    est0 = allowed_along(base, CONFIG_2, UNIT_X).estimate.v_max
    brakes = srms_governor(brake_torques=list(factor * base.config.brake_torques))
    distance = srms_governor(stop_distance=factor * base.config.stop_distance)
    angle = srms_governor(stop_angle=factor * base.config.stop_angle)
    assert allowed_along(brakes, CONFIG_2, UNIT_X).estimate.v_max == pytest.approx(
        math.sqrt(factor) * est0, rel=1e-9)
    assert allowed_along(distance, CONFIG_2, UNIT_X).estimate.v_max == pytest.approx(
        math.sqrt(factor) * est0, rel=1e-9)
    yaw = np.array([0, 0, 0, 0, 0, 1.0])
    w0 = allowed_along(base, CONFIG_2, yaw).estimate.w_max
    assert allowed_along(angle, CONFIG_2, yaw).estimate.w_max == pytest.approx(
        math.sqrt(factor) * w0, rel=1e-9)


def test_caps_bound_the_output():
    gov = srms_governor(mode='clip', max_linear_speed=0.01)
    out = gov.step(CONFIG_1, [0.05, 0, 0, 0, 0, 0])
    assert out.twist[0] == pytest.approx(0.01, rel=1e-12) and out.binding == 'linear_cap'
    gov = srms_governor(mode='clip')
    out = gov.step(CONFIG_2, [0, 0, 0, 0.05, 0, 0])          # roll: joint-rate bound
    assert out.binding == 'joint_rate'
    rates = np.abs(kernels.damped_pinv(gov.arm.state(CONFIG_2).jacobian, 1e-6) @ out.twist)
    assert np.max(rates / gov.config.joint_rate_limits) == pytest.approx(1.0, rel=1e-9)


def test_fail_safes_zero_the_output_with_a_reason():
    gov = srms_governor()
    for cmd, why in (([math.nan, 0, 0, 0, 0, 0], 'non-finite command'),
                     ([0, 0, 0, 0, math.inf, 0], 'non-finite command')):
        out = gov.step(CONFIG_1, cmd)
        assert out.level == ERROR and why in out.reason and not np.any(out.twist)
    out = gov.step(None, [1.0, 0, 0, 0, 0, 0], 'joint states stale')
    assert out.level == ERROR and out.reason == 'joint states stale'
    out = gov.step(np.array([0.0, math.nan, 0, 0, 0, 0]), [1.0, 0, 0, 0, 0, 0])
    assert out.level == ERROR and not np.any(out.twist)
    # Wrist yaw at 90 deg lines the roll axis up with the pitch axes: rank 5 (singular). The
    # lost direction is not reachable.
    singular = np.radians([-90.0, 90.0, -71.0, 0.0, 90.0, 0.0])
    u, s, vt = np.linalg.svd(gov.arm.state(singular).jacobian)
    assert s[-1] < 1e-9
    out = gov.step(singular, u[:, -1] / np.max(np.abs(u[:, -1])))
    assert out.level == ERROR and 'not reachable' in out.reason
    assert not np.any(out.twist) and not np.any(out.max_safe)
    # No command: zero, not an error.
    out = gov.step(CONFIG_1, [0.0] * 6)
    assert out.level == OK and not np.any(out.twist)


def test_a_direction_the_brakes_cannot_resist_is_zero():
    gov = srms_governor(mode='clip', brake_torques=[805.0, 805.0, 565.0, 0.0, 0.0, 0.0])
    # Rotation with the wrist brakes off and the shoulder/elbow locked by the motion choice:
    # find a command moving only wrist joints.
    state = gov.arm.state(CONFIG_2)
    qdot = np.array([0, 0, 0, 0.01, 0, 0])
    out = gov.step(CONFIG_2, state.jacobian @ qdot)
    assert out.level == ERROR and 'cannot resist' in out.reason and not np.any(out.twist)


def test_joint_state_monitor():
    mon = JointStateMonitor(SRMS_JOINTS, timeout=0.5)
    assert mon.latest(0.0) == (None, 'no joint state received yet')
    names = list(reversed(SRMS_JOINTS)) + ['gripper']
    q = np.arange(6.0) * 0.1
    positions = list(q[::-1]) + [9.0]
    assert mon.update(names, positions, 10.0, now=10.0) is None
    got, why = mon.latest(10.2)
    np.testing.assert_allclose(got, q) and why == ''
    assert 'stale' in mon.latest(10.6)[1]
    assert 'lacks joints' in mon.update(names[1:], positions[1:], None, 10.7)
    assert '7 names but 6 positions' in mon.update(names, positions[:6], None, 10.7)
    bad = list(positions)
    bad[2] = math.nan
    assert 'non-finite positions' in mon.update(names, bad, None, 10.7)
    assert 'went backward' in mon.update(names, positions, 9.9, 10.7)
    assert 'twice' in mon.update(names + ['wrist_roll'], positions + [0.0], None, 10.7)
    # By stamp: received now but stamped 0.7 s ago.
    assert mon.update(names, positions, 10.1, 10.8) is None
    assert 'stamp is 0.700 s old' in mon.latest(10.8)[1]
    # A stamp ahead of the node's clock is in the future, not negatively old: 1e7 s ahead was
    # logged with a negative age, "stamp is -10000000.000 s old".
    assert mon.update(names, positions, 1e7 + 10.8, 10.8) is None
    assert mon.latest(10.8)[1] == 'joint state stamp is 10000000.000 s in the future ' \
        '(timeout 0.5 s)'
    # ahead by less than the timeout is accepted, as behind by less is
    assert mon.update(names, positions, 1e7 + 10.8, 1e7 + 10.5) is None
    assert mon.latest(1e7 + 10.5)[1] == ''
    # the node's own clock going back (a bag replayed from its start on /clock)
    assert 'the clock went back 2.000 s' in mon.latest(1e7 + 8.5)[1]


def chain_governor(joints, **overrides):
    """Return a governor for an inline chain with every per-joint array sized to it."""
    from rms_rate_governor.core.governor import Governor
    from rms_rate_governor.core.model import ArmModel
    from rms_rate_governor.core.params import build_config

    n = len(joints)
    names = [f'j{k}' for k in range(n)]
    urdf = chain_urdf(joints)
    cfg = build_config(dict(joint_names=names, base_frame='base', tool_frame='tool',
                            command_frame='base', brake_torques=[100.0] * n,
                            joint_rate_limits=[1.0] * n, base_mass=1000.0,
                            base_com=[0.0, 0.0, 0.0], mode='clip', robot_description=urdf,
                            **overrides))
    return Governor(ArmModel(urdf, names, 'base', 'tool', 'base'), cfg)


def test_redundant_and_deficient_arms_use_the_damped_least_squares_solution():
    seven = chain_governor([('revolute', '0 0 1', '0 0 0'), ('revolute', '0 1 0', '0 0 0.3'),
                            ('revolute', '1 0 0', '0 0 0'), ('revolute', '0 1 0', '0.8 0 0'),
                            ('revolute', '1 0 0', '0.7 0 0'), ('revolute', '0 1 0', '0 0 0'),
                            ('revolute', '1 0 0', '0.1 0 0')])
    q7 = np.array([0.2, 0.5, 0.1, -1.0, 0.3, 0.6, 0.1])
    cmd = np.array([0.01, -0.02, 0.005, 0.0, 0.0, 0.0])
    out = seven.step(q7, cmd)
    assert out.level != ERROR and np.any(out.twist)
    parallel_part(out.twist, cmd)
    # least-norm joint rates: J qdot = xi with qdot in the row space of J
    jac = seven.arm.state(q7).jacobian
    qdot = out.estimate.joint_rates
    np.testing.assert_allclose(jac @ qdot, out.twist / np.linalg.norm(out.twist) *
                               np.linalg.norm(jac @ qdot), atol=1e-9)
    np.testing.assert_allclose(qdot, np.linalg.pinv(jac) @ (jac @ qdot), atol=1e-9)
    # Five joints: reachable twists get a speed, the others zero.
    five = chain_governor([('revolute', '0 0 1', '0 0 0'), ('revolute', '0 1 0', '0 0 0.3'),
                           ('revolute', '0 1 0', '0.8 0 0'), ('revolute', '0 1 0', '0.7 0 0'),
                           ('revolute', '1 0 0', '0.1 0 0')])
    q5 = np.array([0.3, 0.4, -0.8, 0.5, 0.2])
    jac5 = five.arm.state(q5).jacobian
    lost = np.linalg.svd(jac5)[0][:, -1] * 0.01
    # A pure translation orthogonal to the lost direction is in the image of J.
    v = np.cross(lost[:3], [0.0, 0.0, 1.0])
    reachable = np.concatenate((0.01 * v / np.linalg.norm(v), np.zeros(3)))
    out = five.step(q5, reachable)
    assert out.level != ERROR and np.any(out.twist)
    parallel_part(out.twist, reachable)
    out = five.step(q5, lost)
    assert out.level == ERROR and 'not reachable' in out.reason


@pytest.mark.parametrize('estimator', ['paper', 'braked_stop'])
@pytest.mark.parametrize('mode', ['clip', 'proportional'])
def test_a_command_too_small_to_have_a_direction_is_no_motion(mode, estimator):
    # its square underflows to zero: no direction, so nothing to govern (and no division by 0)
    gov = srms_governor(mode=mode, estimator=estimator)
    for tiny in (1e-170, 1e-200, 5e-324):
        out = gov.step(CONFIG_2, [tiny, 0.0, 0.0, 0.0, 0.0, tiny])
        assert (out.level, out.reason) == (OK, 'no motion commanded') and not out.twist.any()


def test_an_internal_failure_gives_zero_with_the_reason():
    gov = srms_governor()

    def broken(*args):
        raise FloatingPointError('injected')
    gov.allowed = broken
    out = gov.step(CONFIG_2, [0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert out.level == ERROR and not out.twist.any() and not out.max_safe.any()
    assert out.reason == 'internal error: FloatingPointError: injected'


def test_an_estimator_without_a_finite_speed_gives_zero():
    # Whatever goes wrong inside an estimator, a speed that is not finite is never published.
    gov = srms_governor(mode='proportional')
    for bad in (math.inf, math.nan):
        gov._paper_scale = lambda *args, bad=bad: (bad, '')
        out = gov.step(CONFIG_2, np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0]))
        assert out.level == ERROR and not out.twist.any()
        assert f'paper gave no finite speed ({bad!r})' == out.reason


def test_every_outcome_of_the_law_keeps_its_promises():
    # Random configurations anywhere within the limits, one in four with the wrist singular
    # (yaw at +-90 deg) and half of those commanded along the lost direction; sticks from
    # released to past full scale; brake delay, margin, tight joint-rate limits and tight caps
    # in some runs; every mode. Each outcome: an ERROR or a released stick is zero; any other
    # output keeps each part's direction and is no faster than its own max_safe twist, which
    # lies along it; a WARN is below what the mode asked for.
    rng = np.random.default_rng(5)
    reasons = collections.Counter()
    for mode, overrides in itertools.product(
            ('proportional', 'full_deflection', 'clip'),
            ({}, {'brake_delay': 0.2, 'speed_margin': 0.9}, {'joint_rate_limits': [0.002] * 6},
             {'max_linear_speed': 0.01, 'max_angular_speed': 0.001})):
        gov = srms_governor(mode=mode, **overrides)
        full = np.array([gov.config.linear_full_scale] * 3 + [gov.config.angular_full_scale] * 3)
        for k in range(120):
            q = rng.uniform(gov.arm.lower, gov.arm.upper)
            cmd = rng.uniform(-1.3, 1.3, 6) * full * rng.integers(0, 2, 6)
            if k % 4 == 0:
                q[4] = math.copysign(math.pi / 2, q[4])
                if k % 8 == 0:
                    lost = np.linalg.svd(gov.arm.state(q).jacobian)[0][:, -1]
                    cmd = 0.5 * lost / np.max(np.abs(lost)) * full
            out = gov.step(q, cmd)
            reasons[out.reason.split(' (')[0]] += 1
            if out.level == ERROR or out.reason == 'no motion commanded':
                assert not out.twist.any(), out.reason
                continue
            # the stick modes follow the deflections, each clipped to [-1, 1]
            parallel_part(out.twist, cmd if mode == 'clip' else np.clip(cmd / full, -1.0, 1.0))
            parallel_part(out.max_safe, out.twist)
            assert np.linalg.norm(out.twist) <= np.linalg.norm(out.max_safe) * (1 + 1e-12)
            assert out.scale < 1.0 if out.level == WARN else out.scale > 1.0 - 1e-9, out.reason
    # every kind of outcome was met
    for kind in ('within limits', 'no motion commanded', 'limited by estimator',
                 'limited by joint_rate', 'limited by linear_cap', 'limited by angular_cap',
                 'direction not reachable at this configuration',
                 'the brakes cannot resist translation along the command',
                 'the brakes cannot resist rotation about the command'):
        assert reasons[kind] > 0, (kind, reasons)
