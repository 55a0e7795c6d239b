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
# the properties every estimator must have
BOTH = pytest.mark.parametrize('estimator', ['paper', 'braked_stop'])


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


def inertia_by_parallel_axes(body, point, axis):
    """Return a body's inertia about ``axis`` through ``point``, by parallel axes."""
    r = body.com - point
    return axis @ body.inertia @ axis + body.mass * (r @ r - (r @ axis) ** 2)


def paper_by_hand(gov, q, twist):
    """
    Return the largest allowed multiple of ``twist`` and what sets it, by docs/algorithm.md.

    Written from the documented formulas with numpy, not the package's kernels: ``qdot`` solves
    ``J qdot = xi`` (numpy's LU; the SRMS's 6 x 6 ``J`` is invertible away from singularities),
    ``B = -tau sign(qdot)``, ``[F; T] = J^-T B``; the paper's ramp gives ``V_max`` (and
    ``omega_max`` with both bodies' inertias about the tip by parallel axes); the brake delay
    ``t_d`` adds ``k |v| t_d`` of free travel to the braked ``D (k |v| / V_max)^2``, so the
    largest ``k`` solves ``D (|v| / V_max)^2 k^2 + t_d |v| k - D = 0``; ``speed_margin``
    multiplies it; then the caps and the first joint to reach its rate limit. Only ``J`` and the
    frames' poses come from the package (``test_model.py`` checks them against finite
    differences).

    :returns: ``(k, binding, V_max, omega_max)``, nan for a part not commanded
    """
    cfg = gov.config
    state = gov.arm.state(q)
    xi = np.asarray(twist, dtype=float)
    qdot = np.linalg.solve(state.jacobian, xi)
    brake = -np.asarray(cfg.brake_torques) * np.sign(qdot)
    brake[np.abs(qdot) <= 1e-9 * np.max(np.abs(qdot))] = 0.0
    wrench = np.linalg.solve(state.jacobian.T, brake)
    v, w = xi[:3], xi[3:]
    nv, nw = np.linalg.norm(v), np.linalg.norm(w)

    def ramp(load, limit, m1, m2):
        t_end = math.sqrt(3.0 * limit * m1 * m2 / ((m1 + m2) * load))
        return 0.5 * load * t_end * (1.0 / m1 + 1.0 / m2)

    def with_delay(speed, limit, top):
        a, b, c = limit * (speed / top) ** 2, cfg.brake_delay * speed, -limit
        return (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)

    v_max = w_max = math.nan
    bounds = []
    if nv > 0.0:
        f_max = -wrench[:3] @ v / nv
        v_max = ramp(f_max, cfg.stop_distance, cfg.base.mass, cfg.payload.mass)
        bounds.append((with_delay(nv, cfg.stop_distance, v_max), 'estimator'))
    if nw > 0.0:
        w_hat = w / nw
        t_max = -wrench[3:] @ w_hat
        i_base = inertia_by_parallel_axes(cfg.base, state.tip_in_base,
                                          state.rot_base_command @ w_hat)
        i_payload = inertia_by_parallel_axes(cfg.payload, np.zeros(3),
                                             state.rot_tool_command @ w_hat)
        w_max = ramp(t_max, cfg.stop_angle, i_base, i_payload)
        bounds.append((with_delay(nw, cfg.stop_angle, w_max), 'estimator'))
    bounds = [(cfg.speed_margin * min(bounds)[0], 'estimator')]
    if nv > 0.0:
        bounds.append((cfg.max_linear_speed / nv, 'linear_cap'))
    if nw > 0.0:
        bounds.append((cfg.max_angular_speed / nw, 'angular_cap'))
    moving = qdot != 0.0
    bounds.append((np.min(np.asarray(cfg.joint_rate_limits)[moving] / np.abs(qdot[moving])),
                   'joint_rate'))
    k, binding = min(bounds, key=lambda b: b[0])
    return k, binding, v_max, w_max


def parallel_part(out, cmd):
    """Every part of the output is a non-negative multiple of the command's part."""
    for a, b in ((out[:3], cmd[:3]), (out[3:], cmd[3:])):
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na == 0.0:
            continue
        assert nb > 0.0
        assert float(a @ b) == pytest.approx(na * nb, rel=1e-9)


def test_the_paper_reference_and_the_hand_computation_agree():
    # the paper's new limit for configuration 1, 32K, along X: 0.250 ft/s (0.0762 m/s)
    gov = srms_governor()
    k, binding, v_max, _ = paper_by_hand(gov, CONFIG_1, UNIT_X)
    assert (k, binding) == (pytest.approx(v_max, rel=1e-12), 'estimator')
    assert k == pytest.approx(0.250 * 0.3048, rel=0.01)


@pytest.mark.parametrize('q', [CONFIG_1, CONFIG_2], ids=['config1', 'config2'])
@pytest.mark.parametrize('overrides', [{}, {'brake_delay': 0.2, 'speed_margin': 0.9}],
                         ids=['no_delay', 'delay_and_margin'])
def test_clip_gives_the_hand_computed_speed_on_every_axis(q, overrides):
    # 1 m/s or 1 rad/s on each axis, and X with yaw together, are all too fast: the output is
    # the hand-computed multiple of the command, bound by what the hand computation says
    # (configuration 2's roll by the wrist's joint rate), and its v_max and w_max are the
    # paper's V_max and omega_max without delay or margin
    gov = srms_governor(mode='clip', **overrides)
    for cmd in [*np.eye(6), np.array([0.2, 0, 0, 0, 0, 0.01])]:
        k, binding, v_max, w_max = paper_by_hand(gov, q, cmd)
        out = gov.step(q, cmd)
        assert k < 1.0
        assert (out.level, out.reason, out.binding) == (WARN, f'limited by {binding} (clipped)',
                                                        binding), cmd
        np.testing.assert_allclose(out.twist, k * cmd, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(out.max_safe, k * cmd, rtol=1e-9, atol=1e-15)
        assert out.scale == pytest.approx(k, rel=1e-9)
        np.testing.assert_allclose([out.v_max, out.w_max], [v_max, w_max], rtol=1e-9)
    # configuration 2 roll without delay or margin: the joint-rate bound, below the paper's speed
    if not overrides:
        assert paper_by_hand(gov, CONFIG_2, np.eye(6)[3])[1] == 'joint_rate'


_YAW = np.array([0, 0, 0, 0, 0, 1.0])


def _yaw_as_by_hand(gov):
    # 1 rad/s of yaw at configuration 1, clipped: the scale, binding and omega_max by hand
    k, binding, _, w_max = paper_by_hand(gov, CONFIG_1, _YAW)
    out = gov.step(CONFIG_1, _YAW)
    assert out.binding == binding and out.scale == pytest.approx(k, rel=1e-9)
    assert out.w_max == pytest.approx(w_max, rel=1e-9)


def test_rotation_of_a_light_base_by_hand():
    # with the orbiter as light as a payload would be, the base's inertia about the tip (mostly
    # its mass times the distance squared) sets the rotation speed: yaw at configuration 1 by
    # hand, with the base's inertia under 1 kg m^2 so that a term of it dropped or misplaced shows
    gov = srms_governor(mode='clip', base_mass=1e-3, base_inertia=[1e-3, 0, 0, 1e-3, 0, 1e-3])
    state = gov.arm.state(CONFIG_1)
    i_base = inertia_by_parallel_axes(gov.config.base, state.tip_in_base,
                                      state.rot_base_command @ _YAW[3:])
    assert 0.0 < i_base < 1.0
    _yaw_as_by_hand(gov)


def test_rotation_of_a_light_payload_by_hand():
    # the same for the payload: a gram at the tool's origin with 1e-3 kg m^2 about every axis
    gov = srms_governor(mode='clip', payload_mass=1e-3, payload_com=[0.0, 0.0, 0.0],
                        payload_inertia=[1e-3, 0, 0, 1e-3, 0, 1e-3])
    state = gov.arm.state(CONFIG_1)
    i_payload = inertia_by_parallel_axes(gov.config.payload, np.zeros(3),
                                         state.rot_tool_command @ _YAW[3:])
    assert i_payload == pytest.approx(1e-3, rel=1e-12)
    _yaw_as_by_hand(gov)


def test_brake_delay_and_margin_by_hand():
    # yaw at configuration 1 with brake_delay 0.2 s and speed_margin 0.9: the angle is
    # omega t_d + A (omega / omega_max)^2 <= A, A = 10 deg; the positive root, times 0.9
    gov = srms_governor(mode='clip', brake_delay=0.2, speed_margin=0.9)
    yaw = np.array([0, 0, 0, 0, 0, 1.0])
    w_max = paper_by_hand(srms_governor(mode='clip'), CONFIG_1, yaw)[0]
    a, t_d = math.radians(10.0), 0.2
    omega = (-t_d + math.sqrt(t_d ** 2 + 4.0 * a * a / w_max ** 2)) / (2.0 * a / w_max ** 2)
    out = gov.step(CONFIG_1, yaw)
    assert out.max_safe[5] == pytest.approx(0.9 * omega, rel=1e-9)
    assert 0.9 * omega < 0.9 * w_max                 # the delay costs speed
    # ... and translation along X the same way, with d = 2 ft
    v_max = paper_by_hand(srms_governor(mode='clip'), CONFIG_1, UNIT_X)[0]
    d = 0.6096
    speed = (-t_d + math.sqrt(t_d ** 2 + 4.0 * d * d / v_max ** 2)) / (2.0 * d / v_max ** 2)
    assert gov.step(CONFIG_1, UNIT_X).max_safe[0] == pytest.approx(0.9 * speed, rel=1e-9)


def test_proportional_worked_example():
    gov = srms_governor(mode='proportional')
    safe = paper_by_hand(gov, CONFIG_1, UNIT_X)[0]           # 0.0762 m/s (0.250 ft/s)
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])          # half deflection
    np.testing.assert_allclose(out.twist, [0.5 * safe, 0, 0, 0, 0, 0], rtol=1e-9)
    np.testing.assert_allclose(out.max_safe, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert (out.level, out.reason, out.scale) == (OK, 'within limits', pytest.approx(1.0))
    # Diagonal stick (0.3, 0.6): ||u||_inf = 0.6 of the safe speed along (1, 2, 0)/sqrt 5,
    # 0.08889 m/s: 0.05333 m/s, which is (0.02385, 0.04770, 0) m/s (docs/algorithm.md).
    out = gov.step(CONFIG_1, [0.3, 0.6, 0, 0, 0, 0])
    diag = np.array([1.0, 2.0, 0, 0, 0, 0]) / math.sqrt(5.0)
    diag_safe = paper_by_hand(gov, CONFIG_1, diag)[0]
    assert diag_safe == pytest.approx(0.08889, abs=5e-6)
    np.testing.assert_allclose(out.twist, 0.6 * diag_safe * diag, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(out.twist[:2], [0.02385, 0.04770], atol=5e-6)
    assert (out.level, out.reason) == (OK, 'within limits')


def test_proportional_stick_shaping_by_hand():
    # linear_full_scale 2 m/s, angular 0.05 rad/s: u = input / full_scale, clipped per axis
    gov = srms_governor(mode='proportional', linear_full_scale=2.0, angular_full_scale=0.05)
    # (1.0, -3.0, 0.5) / 2 = (0.5, -1.5 -> -1, 0.25): ||u||_inf = 1, the safe speed along u
    u = np.array([0.5, -1.0, 0.25, 0, 0, 0])
    out = gov.step(CONFIG_1, [1.0, -3.0, 0.5, 0, 0, 0])
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, u)[0] * u, rtol=1e-9,
                               atol=1e-15)
    assert (out.level, out.reason) == (OK, 'within limits')
    # (0.01, 0, -0.1) rad/s / 0.05 = (0.2, 0, -2 -> -1)
    u = np.array([0, 0, 0, 0.2, 0, -1.0])
    out = gov.step(CONFIG_1, [0, 0, 0, 0.01, 0, -0.1])
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, u)[0] * u, rtol=1e-9,
                               atol=1e-15)
    # roll alone, 0.02 / 0.05 = 0.4 of the safe roll rate (the angular scale, not the linear)
    roll = np.array([0, 0, 0, 1.0, 0, 0])
    out = gov.step(CONFIG_1, 0.02 * roll)
    np.testing.assert_allclose(out.twist, 0.4 * paper_by_hand(gov, CONFIG_1, roll)[0] * roll,
                               rtol=1e-9)
    # each axis alone, half deflected: half the safe speed along it
    for axis in range(6):
        unit = np.eye(6)[axis]
        out = gov.step(CONFIG_1, unit * (1.0 if axis < 3 else 0.025))
        np.testing.assert_allclose(out.twist, 0.5 * paper_by_hand(gov, CONFIG_1, unit)[0] * unit,
                                   rtol=1e-9, err_msg=str(axis))
    # a stick past full scale on a slower axis: (0.4, 5.0 -> 1) m/s / 2 is along (0.2, 1)
    u = np.array([0.2, 1.0, 0, 0, 0, 0])
    out = gov.step(CONFIG_1, [0.4, 5.0, 0, 0, 0, 0])
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, u)[0] * u, rtol=1e-9,
                               atol=1e-15)


def test_proportional_sticks_of_different_deflections_by_hand():
    # Translation (1, 1, 1) at full deflection, yaw at 0.5, with a 1 rad/s angular cap so that
    # the rotation binds what the sticks ask for at the caps, intent = (0.6096 (1, 1, 1);
    # 0.5 (0, 0, 1)): its allowed multiple k1. Each stick gets its deflection of its part of
    # k1 intent, so the output asks for half of its rotation: the candidate. It no longer
    # points along intent, so its own allowed multiple k2 (> 1: the rotation no longer binds)
    # sets max_safe.
    gov = srms_governor(mode='proportional', max_angular_speed=1.0)
    intent = np.array([0.6096, 0.6096, 0.6096, 0, 0, 0.5])
    k1 = paper_by_hand(gov, CONFIG_1, intent)[0]
    candidate = k1 * intent * [1.0, 1.0, 1.0, 0.5, 0.5, 0.5]
    k2 = paper_by_hand(gov, CONFIG_1, candidate)[0]
    assert k2 > 1.5
    out = gov.step(CONFIG_1, [1.0, 1.0, 1.0, 0, 0, 0.5])
    np.testing.assert_allclose(out.twist, candidate, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(out.max_safe, k2 * candidate, rtol=1e-9, atol=1e-15)
    assert (out.level, out.reason) == (OK, 'within limits')


@BOTH
def test_an_output_along_the_stick_is_not_asked_again(estimator):
    # proportional, one part deflected: the output is a multiple of the stick's direction, so
    # the allowed multiple along it follows from the first answer by its length; asking again
    # (a second braked_stop search) would double the command's cost for the same number. With
    # the cap binding, the output is exactly as long as the twist the stick asks for (ratio 1).
    for caps, sticks in (({}, ([0.5, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0.02],
                               [0.4, 0, 0.3, 0, 0, 0])),
                         ({'max_linear_speed': 0.01}, ([0.5, 0, 0, 0, 0, 0],))):
        gov = srms_governor(mode='proportional', estimator=estimator, **caps)
        asked = []
        allowed = gov.allowed

        def counted(state, jinv, direction, asked=asked, allowed=allowed):
            asked.append(np.array(direction))
            return allowed(state, jinv, direction)
        gov.allowed = counted
        for stick in sticks:
            asked.clear()
            out = gov.step(CONFIG_1, stick)
            assert out.level != ERROR and out.twist.any() and len(asked) == 1, (caps, stick)
            parallel_part(out.twist, np.asarray(stick))
    assert out.binding == 'linear_cap' and out.twist[0] == pytest.approx(0.005, rel=1e-12)


def test_a_refusal_of_the_output_direction_is_zero_with_its_reason():
    # when the mode's output no longer points along the stick, the governor asks again along
    # the output; a refusal there is a zero with its reason, as the first one is
    from rms_rate_governor.core.governor import Allowed

    gov = srms_governor(mode='proportional', max_angular_speed=1.0)
    real, calls = gov.allowed, []

    def second_refused(state, jinv, direction):
        calls.append(direction)
        got = real(state, jinv, direction)
        return got if len(calls) == 1 else Allowed(0.0, got.estimate, 'estimator', 'refused')
    gov.allowed = second_refused
    out = gov.step(CONFIG_1, [1.0, 1.0, 1.0, 0, 0, 0.5])
    assert len(calls) == 2
    assert (out.level, out.reason) == (ERROR, 'refused') and not out.twist.any()


def test_full_deflection_worked_example():
    gov = srms_governor(mode='full_deflection')
    nominal = gov.config.nominal_linear_speed                # 0.153 ft/s, the old limit
    assert nominal == 0.0466344
    safe = paper_by_hand(gov, CONFIG_1, UNIT_X)[0]
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])           # 0.5 x 0.0466344 m/s
    np.testing.assert_allclose(out.twist, [0.0233172, 0, 0, 0, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(out.max_safe, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert (out.level, out.reason, out.scale) == (OK, 'within limits', pytest.approx(1.0))
    out = gov.step(CONFIG_1, [0.97, 0, 0, 0, 0, 0])          # below the 0.98 threshold
    np.testing.assert_allclose(out.twist[0], 0.97 * 0.0466344, rtol=1e-12)
    assert out.reason == 'within limits'
    out = gov.step(CONFIG_1, [0.99, 0, 0, 0, 0, 0])          # full deflection: the safe max
    np.testing.assert_allclose(out.twist, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert (out.level, out.reason) == (OK, 'within limits (linear full deflection)')
    # A nominal limit above the safe speed is cut to the safe speed (WARN).
    gov = srms_governor(mode='full_deflection', nominal_linear_speed=1.0)
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    assert out.twist[0] == pytest.approx(safe, rel=1e-9)
    assert (out.level, out.reason) == (WARN, 'limited by estimator')


def test_full_deflection_at_the_threshold_exactly():
    # "at or beyond the threshold": a stick of exactly 0.75 (representable) is at full
    # deflection, and 0.75 - 2^-52 is not
    gov = srms_governor(mode='full_deflection', full_deflection_threshold=0.75)
    cfg = gov.config
    safe = paper_by_hand(gov, CONFIG_1, UNIT_X)[0]
    out = gov.step(CONFIG_1, [0.75, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(out.twist, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert (out.level, out.reason) == (OK, 'within limits (linear full deflection)')
    below = 0.75 - 2.0 ** -52
    out = gov.step(CONFIG_1, [below, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(out.twist, [below * cfg.nominal_linear_speed, 0, 0, 0, 0, 0],
                               rtol=1e-12)
    assert out.reason == 'within limits'
    # rotation: yaw 0.75 gives the safe yaw rate
    yaw = np.array([0, 0, 0, 0, 0, 1.0])
    out = gov.step(CONFIG_1, 0.75 * yaw)
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, yaw)[0] * yaw, rtol=1e-9)
    assert out.reason == 'within limits (angular full deflection)'
    # both at the threshold: the fastest twist along what the two sticks ask for at the caps
    cmd = np.array([0.75, 0, 0, 0, 0, 0.75])
    intent = np.array([0.75 * cfg.max_linear_speed, 0, 0, 0, 0, 0.75 * cfg.max_angular_speed])
    out = gov.step(CONFIG_1, cmd)
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, intent)[0] * intent,
                               rtol=1e-9, atol=1e-15)
    assert out.reason == 'within limits (linear full deflection, angular full deflection)'


def test_full_deflection_with_one_stick_full_and_the_other_nominal():
    # X at 0.99 (full), yaw at 0.5 (nominal): the translation at the top of the combined
    # direction's allowed multiple k1 of what the sticks ask for at the caps, the rotation at
    # 0.5 x nominal; the output then is that candidate, times its own allowed multiple k2 if
    # below 1
    gov = srms_governor(mode='full_deflection')
    cfg = gov.config
    intent = np.array([0.99 * cfg.max_linear_speed, 0, 0, 0, 0, 0.5 * cfg.max_angular_speed])
    k1 = paper_by_hand(gov, CONFIG_1, intent)[0]
    candidate = np.array([k1 * intent[0], 0, 0, 0, 0, 0.5 * cfg.nominal_angular_speed])
    k2 = paper_by_hand(gov, CONFIG_1, candidate)[0]
    out = gov.step(CONFIG_1, [0.99, 0, 0, 0, 0, 0.5])
    np.testing.assert_allclose(out.twist, candidate * min(1.0, k2), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(out.max_safe, candidate * k2, rtol=1e-9, atol=1e-15)
    level, why = (WARN, 'limited by estimator') if k2 < 1.0 else (OK, 'within limits')
    assert (out.level, out.reason) == (level, f'{why} (linear full deflection)')


def test_full_deflection_cuts_only_the_part_whose_nominal_is_too_fast():
    # nominal translation 1 m/s (above the safe speed), X and yaw at 0.5: the translation is cut
    # to its part of k1 intent, the rotation keeps 0.5 x its nominal 0.00869174 rad/s; a
    # uniform scale of the whole twist instead would slow the rotation too
    gov = srms_governor(mode='full_deflection', nominal_linear_speed=1.0)
    cfg = gov.config
    intent = np.array([0.5 * cfg.max_linear_speed, 0, 0, 0, 0, 0.5 * cfg.max_angular_speed])
    k1 = paper_by_hand(gov, CONFIG_1, intent)[0]
    candidate = np.array([k1 * intent[0], 0, 0, 0, 0, 0.5 * 0.00869174])
    assert candidate[5] < k1 * intent[5]                 # the rotation's nominal is not cut
    k2 = paper_by_hand(gov, CONFIG_1, candidate)[0]
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0.5])
    np.testing.assert_allclose(out.twist, candidate * min(1.0, k2), rtol=1e-9, atol=1e-15)
    assert (out.level, out.reason) == (WARN, 'limited by estimator')


def test_the_reason_names_the_part_the_brakes_cannot_resist():
    # _no_resistance from the paper's scalars by hand: translation resisted (V_max 0.08 m/s),
    # rotation not (omega_max 0, T_max -3 N m)
    from rms_rate_governor.core.governor import _no_resistance

    nan = math.nan
    scalars = kernels.PaperScalars(f_max=50.0, t_max=-3.0, inertia_base=nan,
                                   inertia_payload=nan, t_end_linear=nan, t_end_angular=nan,
                                   v_max=0.08, w_max=0.0, rate_sum=1.0, v_norm=0.1, w_norm=0.1,
                                   rate_bound=nan)
    assert _no_resistance(scalars) == \
        'the brakes cannot resist rotation about the command (T_max = -3 N m)'
    assert _no_resistance(scalars._replace(v_max=0.0, f_max=-2.0)) == \
        'the brakes cannot resist translation along the command (F_max = -2 N)'
    assert _no_resistance(scalars._replace(w_max=0.01)) == ''
    assert _no_resistance(scalars._replace(w_norm=0.0, w_max=nan)) == ''


def test_full_deflection_with_a_zero_nominal_speed_moves_only_at_full_deflection():
    gov = srms_governor(mode='full_deflection', nominal_linear_speed=0.0)
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    assert (out.level, out.reason) == (OK, 'no motion commanded') and not out.twist.any()
    out = gov.step(CONFIG_1, [0.99, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, UNIT_X)[0] * UNIT_X,
                               rtol=1e-9)


def test_full_deflection_cuts_a_nominal_speed_above_the_safe_one_along_the_stick():
    # Below the threshold with nominal 1 m/s (above the safe speed): the stick's direction at
    # the safe speed along it, whatever the stick's length: (0.3, 0.4, 0) has length 0.5
    gov = srms_governor(mode='full_deflection', nominal_linear_speed=1.0,
                        nominal_angular_speed=1.0)
    u = np.array([0.3, 0.4, 0, 0, 0, 0])
    out = gov.step(CONFIG_1, u)
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, u)[0] * u, rtol=1e-9,
                               atol=1e-15)
    assert (out.level, out.reason) == (WARN, 'limited by estimator')
    u = np.array([0, 0, 0, 0, 0.2, -0.1])
    out = gov.step(CONFIG_1, u)
    np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, u)[0] * u, rtol=1e-9,
                               atol=1e-15)
    assert (out.level, out.reason) == (WARN, 'limited by estimator')
    # each axis alone
    for axis in range(6):
        unit = np.eye(6)[axis]
        out = gov.step(CONFIG_1, 0.5 * unit)
        np.testing.assert_allclose(out.twist, paper_by_hand(gov, CONFIG_1, unit)[0] * unit,
                                   rtol=1e-9, err_msg=str(axis))


def test_clip_worked_example():
    gov = srms_governor(mode='clip')
    safe = paper_by_hand(gov, CONFIG_1, UNIT_X)[0]
    slow = gov.step(CONFIG_1, [0.05, 0, 0, 0, 0, 0])         # below 0.07626 m/s: passes
    np.testing.assert_allclose(slow.twist, [0.05, 0, 0, 0, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(slow.max_safe, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert (slow.level, slow.reason, slow.scale) == (OK, 'within limits', pytest.approx(1.0))
    fast = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])         # 0.07626 / 0.5 = 0.1525
    np.testing.assert_allclose(fast.twist, [safe, 0, 0, 0, 0, 0], rtol=1e-9)
    assert fast.scale == pytest.approx(safe / 0.5, rel=1e-9)
    assert fast.scale == pytest.approx(0.1525, abs=1e-4)
    assert (fast.level, fast.reason) == (WARN, 'limited by estimator (clipped)')
    # a command within 1e-9 of the safe speed counts as not limited (OK); 1e-8 over is cut
    # (WARN); both say clipped
    near = gov.step(CONFIG_1, [safe * (1 + 1e-11), 0, 0, 0, 0, 0])
    assert (near.level, near.reason) == (OK, 'within limits (clipped)')
    assert near.twist[0] == pytest.approx(safe, rel=1e-12)
    over = gov.step(CONFIG_1, [safe * (1 + 1e-8), 0, 0, 0, 0, 0])
    assert (over.level, over.reason) == (WARN, 'limited by estimator (clipped)')
    # 0.2 m/s in x and 0.01 rad/s in yaw, together: one scale keeps the direction, 0.381 ->
    # (0.07626 m/s, 0.00381 rad/s)
    cmd = np.array([0.2, 0, 0, 0, 0, 0.01])
    fast = gov.step(CONFIG_1, cmd)
    k = paper_by_hand(gov, CONFIG_1, cmd)[0]
    assert k == pytest.approx(0.381, abs=5e-4)
    np.testing.assert_allclose(fast.twist, k * cmd, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(fast.twist[[0, 5]], [0.07626, 0.00381], atol=5e-6)
    assert (fast.level, fast.reason) == (WARN, 'limited by estimator (clipped)')
    # a command exactly at the linear cap (its allowed multiple exactly 1) passes unclipped
    capped = srms_governor(mode='clip', max_linear_speed=0.01)
    at_cap = capped.step(CONFIG_1, [0.01, 0, 0, 0, 0, 0])
    assert at_cap.scale == 1.0 and (at_cap.level, at_cap.reason) == (OK, 'within limits')


@BOTH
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
    # 0.05 m/s against a 0.01 m/s cap: 0.01 m/s, scale 0.01 / 0.05 = 0.2
    gov = srms_governor(mode='clip', max_linear_speed=0.01)
    out = gov.step(CONFIG_1, [0.05, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(out.twist, [0.01, 0, 0, 0, 0, 0], rtol=1e-12)
    assert out.scale == pytest.approx(0.2, rel=1e-12)
    assert (out.level, out.reason, out.binding) == (WARN, 'limited by linear_cap (clipped)',
                                                    'linear_cap')
    # 0.005 rad/s of yaw against a 0.001 rad/s cap
    gov = srms_governor(mode='clip', max_angular_speed=0.001)
    out = gov.step(CONFIG_1, [0, 0, 0, 0, 0, 0.005])
    np.testing.assert_allclose(out.twist, [0, 0, 0, 0, 0, 0.001], rtol=1e-12)
    assert (out.level, out.reason, out.binding) == (WARN, 'limited by angular_cap (clipped)',
                                                    'angular_cap')
    # configuration 2 roll: the first joint to reach its rate limit sets the speed; J^-1 by
    # numpy's LU, so no kernel is asked
    gov = srms_governor(mode='clip')
    out = gov.step(CONFIG_2, [0, 0, 0, 0.05, 0, 0])
    assert (out.level, out.reason, out.binding) == (WARN, 'limited by joint_rate (clipped)',
                                                    'joint_rate')
    rates = np.abs(np.linalg.solve(gov.arm.state(CONFIG_2).jacobian, out.twist))
    assert np.max(rates / gov.config.joint_rate_limits) == pytest.approx(1.0, rel=1e-9)


@BOTH
def test_fail_safes_zero_the_output_with_a_reason(estimator):
    # none of these reaches the estimator, so braked_stop integrates no stop
    gov = srms_governor(estimator=estimator)

    def zeroed(out, reason):
        assert (out.level, out.reason) == (ERROR, reason)
        assert not out.twist.any() and not out.max_safe.any() and out.scale == 0.0

    for cmd in ([math.nan, 0, 0, 0, 0, 0], [0, 0, 0, 0, math.inf, 0], [1.0, 0, 0, 0, 0],
                [0.1, 0, 0, 0, 0, 0, 0], [[0.1, 0, 0, 0, 0, 0]]):
        zeroed(gov.step(CONFIG_1, cmd), 'non-finite command')
    zeroed(gov.step(None, [1.0, 0, 0, 0, 0, 0], 'joint states stale'), 'joint states stale')
    zeroed(gov.step(None, [1.0, 0, 0, 0, 0, 0]), 'no joint state')
    for q in (np.array([0.0, math.nan, 0, 0, 0, 0]), np.zeros(5), np.zeros(7), np.zeros((1, 6))):
        zeroed(gov.step(q, [1.0, 0, 0, 0, 0, 0]), 'non-finite joint state')
    # Wrist yaw at 90 deg lines the roll axis up with the pitch axes: rank 5 (singular). The
    # lost direction is not reachable: its residual is 0.962, over the 1 % tolerance.
    singular = np.radians([-90.0, 90.0, -71.0, 0.0, 90.0, 0.0])
    u, s, vt = np.linalg.svd(gov.arm.state(singular).jacobian)
    assert s[-1] < 1e-9
    zeroed(gov.step(singular, u[:, -1] / np.max(np.abs(u[:, -1]))),
           'direction not reachable at this configuration (residual 0.962 > 0.01: singular)')
    refused = allowed_along(gov, singular, u[:, -1])
    assert refused.scale == 0.0 and refused.reason.startswith('direction not reachable')
    # No command: zero, not an error.
    out = gov.step(CONFIG_1, [0.0] * 6)
    assert (out.level, out.reason) == (OK, 'no motion commanded') and not out.twist.any()
    assert out.scale == 1.0
    # a Jacobian that is not finite (pinocchio's frame data spoilt)
    frame_data = gov.arm.frame_data

    def spoilt(q):
        data = list(frame_data(q))
        data[0] = data[0] * math.nan
        return tuple(data)
    gov.arm.frame_data = spoilt
    zeroed(gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0]), 'non-finite Jacobian')


@BOTH
def test_joint_rates_unusable_when_either_check_is_not_finite(estimator):
    # the residual and the joint rates' sum are each checked for being finite, alone and together
    gov = srms_governor(estimator=estimator)
    for residual, total in ((0.0, math.inf), (math.nan, 1.0), (math.inf, math.nan)):
        assert gov._unusable(residual, total) == 'non-finite joint rates (singular Jacobian)'
    assert gov._unusable(0.0, 1.0) == ''
    # a residual exactly at direction_tolerance is reachable; one ulp above it is not
    tolerance = gov.config.direction_tolerance
    assert gov._unusable(tolerance, 1.0) == ''
    assert gov._unusable(np.nextafter(tolerance, 1.0), 1.0).startswith('direction not reachable')


@pytest.mark.parametrize('estimator, reason', [
    ('paper', 'the brakes cannot resist translation along the command (F_max = -0 N)'),
    ('braked_stop', 'braked_stop found no stop along the command (frozen inertia)')])
def test_a_direction_the_brakes_cannot_resist_is_zero(estimator, reason):
    # the wrist brakes off and a command that moves only wrist pitch
    gov = srms_governor(mode='clip', estimator=estimator,
                        brake_torques=[805.0, 805.0, 565.0, 0.0, 0.0, 0.0])
    state = gov.arm.state(CONFIG_2)
    qdot = np.array([0, 0, 0, 0.01, 0, 0])
    out = gov.step(CONFIG_2, state.jacobian @ qdot)
    assert (out.level, out.reason) == (ERROR, reason) and not np.any(out.twist)


def test_a_rotation_the_paper_brakes_cannot_resist_is_zero():
    # the roll brake off and a pure rotation about the roll axis (at configuration 1 the tip is
    # on it): only the roll joint moves (the others at 1e-16 of it count as still), so
    # T_max = 0 |qdot_roll| = 0
    gov = srms_governor(mode='clip', brake_torques=[805.0, 805.0, 565.0, 281.0, 281.0, 0.0])
    axis = gov.arm.state(CONFIG_1).jacobian[3:, 5]
    out = gov.step(CONFIG_1, np.concatenate((np.zeros(3), 0.01 * axis)))
    assert out.level == ERROR and out.reason in (
        f'the brakes cannot resist rotation about the command (T_max = {zero:g} N m)'
        for zero in (0.0, -0.0))
    assert not out.twist.any()


def test_braked_stop_worked_example():
    # docs/algorithm.md: braked_stop allows 0.1253 m/s along +X at configuration 1; its v_max
    # is the allowed speed (margin included), w_max nan without a rotation
    gov = srms_governor(mode='clip', estimator='braked_stop')
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    assert out.max_safe[0] == pytest.approx(0.1253, abs=5e-5)
    assert (out.level, out.reason, out.binding) == (WARN, 'limited by estimator (clipped)',
                                                    'estimator')
    assert out.v_max == pytest.approx(out.max_safe[0], rel=1e-12) and math.isnan(out.w_max)
    # speed_margin 0.9 multiplies the vouched scale
    margin = srms_governor(mode='clip', estimator='braked_stop', speed_margin=0.9)
    got = margin.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    assert got.max_safe[0] == pytest.approx(0.9 * out.max_safe[0], rel=1e-9)
    assert got.v_max == pytest.approx(got.max_safe[0], rel=1e-12)
    # yaw alone: w_max is the allowed rate, v_max nan
    out = gov.step(CONFIG_1, [0, 0, 0, 0, 0, 0.05])
    assert out.w_max == pytest.approx(out.max_safe[5], rel=1e-12) and math.isnan(out.v_max)
    # together with yaw: v_max and w_max are each part of the allowed twist
    out = gov.step(CONFIG_1, [0.2, 0, 0, 0, 0, 0.01])
    np.testing.assert_allclose([out.v_max, out.w_max], out.max_safe[[0, 5]], rtol=1e-12)
    assert out.max_safe[5] == pytest.approx(0.05 * out.max_safe[0], rel=1e-12)


def test_a_braked_stop_refusal_is_zero_with_its_reason():
    from dataclasses import replace

    gov = srms_governor(mode='clip', estimator='braked_stop')
    gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    real = gov._stopper.safe_scale
    gov._stopper.safe_scale = lambda *args: replace(real(*args), scale=0.0, reason='refused')
    out = gov.step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
    assert (out.level, out.reason) == (ERROR, 'refused') and not out.twist.any()


def test_joint_state_monitor():
    mon = JointStateMonitor(SRMS_JOINTS, timeout=0.5)
    assert mon.latest(0.0) == (None, 'no joint state received yet')
    names = list(reversed(SRMS_JOINTS)) + ['gripper']
    q = np.arange(6.0) * 0.1
    positions = list(q[::-1]) + [9.0]
    velocities = list(-q[::-1]) + [1.0]
    assert mon.update(names, positions, 10.0, now=10.0, velocities=velocities) is None
    got, why = mon.latest(10.2)
    np.testing.assert_array_equal(got, q)
    np.testing.assert_array_equal(mon.qdot, -q)
    assert why == ''
    # exactly the timeout old (10.5 - 10.0 = 0.5 exactly) is still fresh; older is stale
    assert mon.latest(10.5)[1] == ''
    assert mon.latest(10.6) == (None, 'joint states stale: last received 0.600 s ago '
                                '(timeout 0.5 s)')
    assert mon.update(names[1:], positions[1:], None, 10.7) == \
        "JointState lacks joints ['wrist_roll']"
    assert mon.update(names, positions[:6], None, 10.7) == \
        'JointState has 7 names but 6 positions'
    assert mon.update(names[:6], positions, None, 10.7) == \
        'JointState has 6 names but 7 positions'
    bad = list(positions)
    bad[2] = math.nan
    assert mon.update(names, bad, None, 10.7) == \
        "JointState has non-finite positions for ['wrist_pitch']"
    assert mon.update(names, positions, 9.75, 10.7) == \
        'JointState stamp went backward by 0.250000 s'
    assert mon.update(names + ['wrist_roll'], positions + [0.0], None, 10.7) == \
        'JointState names a joint twice'
    np.testing.assert_array_equal(mon.qdot, -q)          # the dropped ones changed nothing
    # the same stamp again is not backward; velocities not one per name, or not finite, are
    # not kept
    assert mon.update(names, positions, 10.0, 10.0, velocities=velocities[:6]) is None
    assert mon.qdot is None
    assert mon.update(names, positions, 10.0, 10.0, velocities=velocities + [2.0]) is None
    assert mon.qdot is None
    spoilt = list(velocities)
    spoilt[0] = math.inf
    assert mon.update(names, positions, 10.0, 10.0, velocities=spoilt) is None
    assert mon.qdot is None
    # By stamp: received now but stamped 0.7 s ago; exactly 0.5 s old is fresh.
    assert mon.update(names, positions, 10.25, 10.75) is None
    assert mon.latest(10.75)[1] == ''
    assert mon.update(names, positions, 10.25, 10.95) is None
    assert mon.latest(10.95) == (None, 'joint state stamp is 0.700 s old (timeout 0.5 s)')
    # A stamp ahead of the node's clock is in the future, not negatively old: 1e7 s ahead was
    # logged with a negative age, "stamp is -10000000.000 s old".
    assert mon.update(names, positions, 1e7 + 10.8, 10.8) is None
    assert mon.latest(10.8)[1] == 'joint state stamp is 10000000.000 s in the future ' \
        '(timeout 0.5 s)'
    # ahead by less than the timeout is accepted, as behind by less is; by exactly the
    # timeout too (stamp 2.5 on a clock at 2.0)
    assert mon.update(names, positions, 1e7 + 10.8, 1e7 + 10.5) is None
    assert mon.latest(1e7 + 10.5)[1] == ''
    # the node's own clock going back (a bag replayed from its start on /clock)
    assert mon.latest(1e7 + 8.5) == (None, 'the clock went back 2.000 s since the last joint '
                                     'state was received (timeout 0.5 s)')
    # ... by exactly the timeout (unstamped, received at 5.0, now 4.5) is accepted
    edge = JointStateMonitor(SRMS_JOINTS, timeout=0.5)
    assert edge.update(names, positions, None, 5.0) is None
    assert edge.latest(4.5)[1] == ''
    assert edge.latest(4.25)[1].startswith('the clock went back 0.750 s')
    assert edge.update(names, positions, 2.5, 2.0) is None
    assert edge.latest(2.0)[1] == ''
    assert edge.latest(1.75) == (None, 'joint state stamp is 0.750 s in the future '
                                 '(timeout 0.5 s)')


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


@BOTH
@pytest.mark.parametrize('mode', ['clip', 'proportional'])
def test_a_command_too_small_to_have_a_direction_is_no_motion(mode, estimator):
    # its square underflows to zero: no direction, so nothing to govern (and no division by 0)
    gov = srms_governor(mode=mode, estimator=estimator)
    for tiny in (1e-170, 1e-200, 5e-324):
        out = gov.step(CONFIG_2, [tiny, 0.0, 0.0, 0.0, 0.0, tiny])
        assert (out.level, out.reason) == (OK, 'no motion commanded') and not out.twist.any()


@BOTH
def test_an_internal_failure_gives_zero_with_the_reason(estimator):
    gov = srms_governor(estimator=estimator)

    def broken(*args):
        raise FloatingPointError('injected')
    gov.allowed = broken
    out = gov.step(CONFIG_2, [0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert out.level == ERROR and not out.twist.any() and not out.max_safe.any()
    assert out.reason == 'internal error: FloatingPointError: injected'


@BOTH
def test_an_estimator_without_a_finite_speed_gives_zero(estimator):
    # Whatever goes wrong inside an estimator, a speed that is not finite or is negative is
    # never published; a zero without the estimator's reason gets one.
    from dataclasses import replace

    gov = srms_governor(mode='proportional', estimator=estimator)
    for bad in (math.inf, math.nan, -1.0, 0.0):
        if estimator == 'paper':
            gov._paper_scale = lambda *args, bad=bad: (bad, '')
        else:
            gov._braked_stop = lambda state, est, v, w, bad=bad: (replace(est, scale_limit=bad),
                                                                  '')
        out = gov.step(CONFIG_2, np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0]))
        assert (out.level, out.reason) == (
            ERROR, f'{estimator} gave no positive finite speed ({bad!r})')
        assert not out.twist.any()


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
