"""rigid_stop: the event-driven Coulomb stop, the free-floating inertia, delay and margin."""

import math

from helpers import CONFIG_1, CONFIG_2, srms_governor
import mujoco
import numpy as np
import pytest

from rms_rate_governor.brake_sim import BrakeSim
from rms_rate_governor.governor import urdf_text
from rms_rate_governor.rate_limit import damped_pinv
from rms_rate_governor.rigid_stop import delayed_speed, predict_stop

ROT_Z = np.array([[0.0], [0.0], [0.0], [0.0], [0.0], [1.0]])


def test_one_joint_stops_as_by_hand():
    # I qddot = -tau: stops after I w / tau, having turned I w^2 / (2 tau).
    inertia, tau, rate = 50.0, 20.0, 0.3
    stop = predict_stop(np.array([[inertia]]), ROT_Z, np.array([tau]), np.array([rate]))
    assert stop.stopped and stop.events == 1
    assert stop.time == pytest.approx(inertia * rate / tau, rel=1e-12)
    assert stop.angle == pytest.approx(inertia * rate ** 2 / (2 * tau), rel=1e-12)
    assert stop.distance == 0.0


def test_uncoupled_joints_stop_one_after_the_other():
    h = np.diag([10.0, 40.0])
    jac = np.zeros((6, 2))
    jac[0, 0] = 1.0                    # joint 0 moves the tool along x, joint 1 along y
    jac[1, 1] = 1.0
    tau = np.array([5.0, 8.0])
    rate = np.array([0.2, -0.1])
    stop = predict_stop(h, jac, tau, rate)
    travel = np.array([10 * 0.2 ** 2 / 10, 40 * 0.1 ** 2 / 16])
    assert stop.events == 2 and stop.time == pytest.approx(max(10 * 0.2 / 5, 40 * 0.1 / 8))
    assert stop.distance == pytest.approx(float(np.hypot(*travel)), rel=1e-12)


@pytest.mark.parametrize('tau_rest, slips', [(100.0, False), (0.5, True)])
def test_a_joint_at_rest_holds_or_breaks_loose(tau_rest, slips):
    # Joint 0 moves and brakes at 10 N m; joint 1 starts at rest. Holding it needs
    # |(H acc)_1| = |h01 / h00| * 10 = 4 N m: a brake of 100 holds, one of 0.5 slips.
    h = np.array([[10.0, 4.0], [4.0, 10.0]])
    jac = np.eye(6)[:, :2]
    stop = predict_stop(h, jac, np.array([10.0, tau_rest]), np.array([1.0, 0.0]))
    assert stop.stopped
    held = predict_stop(h, jac, np.array([10.0, 1e9]), np.array([1.0, 0.0]))
    # with joint 1 held, joint 0 alone: 10 * 1^2 / (2 * 10) = 0.5 rad
    assert held.distance == pytest.approx(0.5, rel=1e-12)
    assert (abs(stop.distance - 0.5) > 1e-3) == slips
    assert (stop.events > 1) == slips


def test_free_floating_inertia_matches_mujoco():
    governor = srms_governor(estimator='rigid_stop')
    sim = BrakeSim(governor.config, urdf_text(governor.config))
    for q in (CONFIG_1, CONFIG_2):
        state = governor.arm.state(q)
        governor.allowed(state, damped_pinv(state.jacobian, 1e-6), np.eye(6)[0])
        h = governor._chain.joint_inertia(q)
        sim.set_configuration(q)
        full = np.zeros((sim.model.nv, sim.model.nv))
        mujoco.mj_fullM(sim.model, sim.data, full)
        j = sim.arm_dofs
        m_bj = full[:6][:, j]
        h_mj = full[np.ix_(j, j)] - m_bj.T @ np.linalg.solve(full[:6, :6], m_bj)
        np.testing.assert_allclose(h, h_mj, rtol=1e-6, atol=1e-6 * np.max(np.abs(h_mj)))


@pytest.mark.parametrize('q, axis', [(CONFIG_1, 0), (CONFIG_2, 5)])
def test_rigid_stop_reaches_the_limit_in_the_simulator(q, axis):
    # The paper allows 0.250 ft/s (x, config 1; the simulator's true maximum is 0.413) and
    # 0.923 deg/s (yaw, config 2; 13 % over the limit). rigid_stop: within 0.5 % of the limit.
    governor = srms_governor(estimator='rigid_stop')
    sim = BrakeSim(governor.config, urdf_text(governor.config))
    direction = np.eye(6)[axis]
    state = governor.arm.state(q)
    est = governor.allowed(state, damped_pinv(state.jacobian, 1e-6), direction).estimate
    ratio, _ = sim.ratio(q, est.scale_limit * direction, governor.config.stop_distance,
                         governor.config.stop_angle, 'distance' if axis < 3 else 'angle')
    assert 0.99 <= ratio <= 1.005


def test_delay_closed_form():
    d, travel, delay, v = 0.6, 2.0, 0.2, 1.0
    s = delayed_speed(travel, d, delay, v)
    assert s * v * delay + travel * s * s == pytest.approx(d, rel=1e-12)
    assert delayed_speed(travel, d, 0.0, v) == pytest.approx(math.sqrt(d / travel))


@pytest.mark.parametrize('estimator', ['paper', 'rigid_stop'])
def test_brake_delay_and_speed_margin_in_the_governor(estimator):
    direction = np.eye(6)[0]

    def allowed(**overrides):
        g = srms_governor(estimator=estimator, **overrides)
        state = g.arm.state(CONFIG_2)
        return g.allowed(state, damped_pinv(state.jacobian, 1e-6), direction).estimate

    first = allowed()
    base = first.scale_limit
    delayed = allowed(brake_delay=0.2).scale_limit
    d, theta = 0.6096, math.radians(10.0)
    if estimator == 'paper':
        # travel grows as (s / s0)^2 d: with the delay, s t_d + d (s / s0)^2 = d
        assert delayed * 0.2 + d * (delayed / base) ** 2 == pytest.approx(d, rel=1e-9)
    else:
        # the delay adds s t_d to the travel (the tool does not turn during it); the stop
        # from the delayed speed then fills what is left of the binding limit, to the
        # iteration's tolerance (0.1 % in speed)
        stop = allowed(brake_delay=0.2).stop
        used = max((delayed * 0.2 + stop.distance) / d, stop.angle / theta)
        assert used == pytest.approx(1.0, abs=3e-3)
        assert delayed < base
    assert allowed(speed_margin=0.9).scale_limit == pytest.approx(0.9 * base, rel=1e-12)


def _reduced_bias(chain, q, qdot):
    """Velocity-product torques of the base-eliminated chain, from pinocchio's RNEA."""
    import pinocchio as pin

    cfg = chain._configuration(q)
    mass = pin.crba(chain.model, chain.data, cfg)
    mass = np.triu(mass) + np.triu(mass, 1).T
    j = chain.idx_v
    coupling = np.linalg.solve(mass[:6, :6], mass[:6][:, j])
    v = np.zeros(chain.model.nv)
    v[j] = qdot
    v[:6] = -coupling @ qdot            # zero momentum: the base moves with the arm
    model = chain.model.copy()
    model.gravity.linear[:] = 0.0
    bias = pin.nonLinearEffects(model, model.createData(), cfg, v)
    return bias[j] - coupling.T @ bias[:6]


def test_christoffel_terms_equal_the_free_floating_bias():
    # The reduced chain is Lagrangian with kinetic energy qdot' H qdot / 2, so its
    # velocity-product torques follow from dH/dq alone; pinocchio's RNEA of the whole
    # floating chain, reduced the same way, must give the same torques.
    from rms_rate_governor import stop_kernel

    governor = srms_governor(estimator='rigid_stop')
    state = governor.arm.state(CONFIG_2)
    governor.allowed(state, damped_pinv(state.jacobian, 1e-6), np.eye(6)[0])
    chain = governor._chain
    h, dh, gamma = chain.local_model(CONFIG_2)
    np.testing.assert_allclose(h, chain.joint_inertia(CONFIG_2), rtol=1e-12)
    rng = np.random.default_rng(5)
    for _ in range(5):
        qdot = rng.normal(size=6) * 0.01
        _, c = stop_kernel._dynamics(h, dh, gamma, np.zeros(6), qdot)
        expected = _reduced_bias(chain, CONFIG_2, qdot)
        # forward differences of step 1e-5 rad: relative error ~1e-4
        np.testing.assert_allclose(c, expected, rtol=0, atol=1e-3 * np.max(np.abs(expected)))


def test_the_nonlinear_stop_holds_where_the_frozen_inertia_did_not():
    # From `rms_brake_sim random --n 200 --seed 1`: a 46 t payload, a rotation about a
    # skewed axis. With H frozen, rigid_stop allowed a speed whose stop turned the tool
    # 1.75 times the 10 deg limit in the simulator. With the velocity-product terms the
    # model's error here is 1.1 %, which speed_margin 0.98 (4 % of travel) covers.
    from rms_rate_governor.params import cylinder_payload

    q = np.array([0.5760164381668251, 1.675126013965396, -1.5324763549847624,
                  -0.02417146599630371, 1.8797962136098394, -1.2953410879360385])
    direction = np.array([0.0, 0.0, 0.0, 0.4447262322490179, 0.6602211699716932,
                          0.6052491925403956])
    ratios = []
    for margin in (1.0, 0.98):
        governor = srms_governor(estimator='rigid_stop', speed_margin=margin,
                                 **cylinder_payload(46287.17882113541))
        sim = BrakeSim(governor.config, urdf_text(governor.config))
        state = governor.arm.state(q)
        est = governor.allowed(state, damped_pinv(state.jacobian, 1e-6), direction).estimate
        ratio, result = sim.ratio(q, est.scale_limit * direction,
                                  governor.config.stop_distance, governor.config.stop_angle)
        assert result.stopped
        ratios.append(ratio)
    assert 0.98 <= ratios[0] <= 1.02
    assert 0.9 <= ratios[1] <= 1.0
