"""The braking simulator: model, frame F, Coulomb accuracy, bisection, stress options."""

import json
import math
import subprocess

from helpers import CONFIG_1, CONFIG_2, random_reachable, srms_governor, venv_executable
import mujoco
import numpy as np
import pytest

from rms_rate_governor.brake_sim import BrakeSim, SimOptions
from rms_rate_governor.governor import urdf_text
from rms_rate_governor.sim_cli import paper_cases, run_case, summarize

FT = 0.3048
X = np.array([1.0, 0, 0, 0, 0, 0])
PITCH = np.array([0, 0, 0, 0, 1.0, 0])


@pytest.fixture(scope='module')
def governor():
    return srms_governor()


@pytest.fixture(scope='module')
def sim(governor):
    return BrakeSim(governor.config, urdf_text(governor.config))


def test_mujoco_model_agrees_with_the_governors(governor, sim):
    # Two URDF importers, two kinematics libraries: the same tool pose and Jacobian.
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = random_reachable(governor.arm, rng)
        sim.set_configuration(q)
        d = sim.data
        rot_b = d.xmat[sim.base_id].reshape(3, 3)
        p_rel = rot_b.T @ (d.xpos[sim.tool_id] - d.xpos[sim.base_id])
        r_rel = rot_b.T @ d.xmat[sim.tool_id].reshape(3, 3)
        p_pin, r_pin = governor.arm.relative_pose(q)
        np.testing.assert_allclose(p_rel, p_pin, atol=1e-9)
        np.testing.assert_allclose(r_rel, r_pin, atol=1e-9)
        np.testing.assert_allclose(sim.tool_jacobian(), governor.arm.state(q).jacobian,
                                   atol=1e-8)
    m = sim.model
    assert m.opt.gravity.tolist() == [0.0, 0.0, 0.0]
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    np.testing.assert_allclose(m.dof_frictionloss[sim.arm_dofs],
                               governor.config.brake_torques)
    assert m.body_mass[sim.base_id] == pytest.approx(governor.config.base_mass)
    assert m.body_mass[m.body('rms_payload').id] == pytest.approx(governor.config.payload_mass)


def test_frame_f_initial_state(sim):
    twist = np.array([0.05, -0.02, 0.01, 0.0, 0.004, -0.002])
    sim.set_configuration(CONFIG_2)
    qvel, momentum = sim.frame_f_velocity(twist)
    m, d = sim.model, sim.data
    d.qvel[:] = qvel
    mujoco.mj_forward(m, d)
    # zero total linear and angular momentum, by summing over the bodies
    mujoco.mj_subtreeVel(m, d)
    linear = d.subtree_linvel[0] * m.body_subtreemass[0]
    assert np.linalg.norm(linear) < 1e-9 * m.body_subtreemass[0] * 0.05
    assert np.linalg.norm(d.subtree_angmom[0]) < 1e-6
    # the tool's velocity relative to the base equals the command
    assert np.linalg.norm(sim.tool_jacobian() @ qvel[sim.arm_dofs] - twist) < 1e-12
    assert momentum < 1e-6


@pytest.mark.parametrize('direction, speed', [(X, 0.250 * FT), (PITCH, math.radians(0.687))])
def test_dry_friction_is_coulomb_accurate(governor, direction, speed):
    # travel ~ speed^2 within 1 %; halving the time step changes the travel < 0.5 %
    sim = BrakeSim(governor.config, urdf_text(governor.config))
    fine = BrakeSim(governor.config, urdf_text(governor.config), SimOptions(timestep=5e-4))
    one = sim.run(CONFIG_1, speed * direction)
    two = sim.run(CONFIG_1, 2.0 * speed * direction)
    half_step = fine.run(CONFIG_1, speed * direction)
    key = 'travel' if direction is X else 'angle'
    a, b, c = (getattr(r, key) for r in (one, two, half_step))
    assert b / a == pytest.approx(4.0, rel=0.01)
    assert c == pytest.approx(a, rel=0.005)
    assert one.stopped and two.stopped
    assert one.final_travel == pytest.approx(one.travel, rel=1e-3)


def test_bisection_finds_the_limit(governor, sim):
    limit = governor.config.stop_distance
    speed, runs = sim.true_max(CONFIG_1, X, limit, governor.config.stop_angle, 'distance',
                               guess=0.07)
    assert runs <= 12
    assert sim.run(CONFIG_1, speed * X).travel / limit == pytest.approx(1.0, abs=2e-3)


def test_brake_delay_adds_the_free_travel(governor, sim):
    speed = 0.05
    delayed = BrakeSim(governor.config, urdf_text(governor.config), SimOptions(brake_delay=0.5))
    extra = delayed.run(CONFIG_1, speed * X).travel - sim.run(CONFIG_1, speed * X).travel
    assert extra == pytest.approx(speed * 0.5, rel=0.05)


def test_stiff_compliance_approaches_rigid(governor, sim):
    # measured: 1e7 N m/rad -1.4 %, 1e8 -0.2 %, 1e9 +0.4 % against rigid (0.0962 m)
    stiff = BrakeSim(governor.config, urdf_text(governor.config),
                     SimOptions(compliance=1e7, max_time=12.0, compliance_hold=2.0))
    assert stiff.timestep == pytest.approx(0.2 * math.sqrt(10.0 / 1e7))
    rigid = sim.run(CONFIG_1, 0.05 * X).travel
    assert stiff.run(CONFIG_1, 0.05 * X).travel == pytest.approx(rigid, rel=0.02)


def test_paper_matrix_subset():
    # 32K, configuration 1, x and z: measured 0.734 ft (efficiency 0.606) and 1.967 ft
    # (0.992); the paper measured 0.990 and 2.365 ft (MIRRORS).
    cases = [c for c in paper_cases(SimOptions())
             if c['payload'] == '32k' and c['config'] == 1 and c['axis'] in ('x', 'z')]
    runs = [run_case(c) for c in cases]
    by_axis = {r['axis']: r for r in runs}
    assert by_axis['x']['travel'] / FT == pytest.approx(0.734, abs=0.01)
    assert by_axis['x']['efficiency'] == pytest.approx(0.606, abs=0.01)
    assert by_axis['z']['travel'] / FT == pytest.approx(1.967, abs=0.01)
    assert all(r['ratio'] <= 1.0 for r in runs)
    summary = summarize(runs)
    assert summary['n'] == 2 and summary['within_limits'] == 1.0
    assert summary['geomean_speedup_over_old'] == pytest.approx(
        math.sqrt((0.250 / 0.153) * (0.324 / 0.153)), rel=0.01)


def test_cli_json_interface():
    out = subprocess.run([venv_executable('rms_brake_sim'), 'random', '--n', '3', '--seed',
                          '2', '--jobs', '1', '--json'], capture_output=True, text=True,
                         timeout=300, check=True)
    doc = json.loads(out.stdout)
    assert doc['summary']['n'] == 3
    assert set(doc['summary']) >= {'n', 'within_limits', 'median_efficiency',
                                   'geomean_efficiency', 'geomean_speedup_over_old'}
    for run in doc['runs']:
        assert set(run) >= {'payload_kg', 'config', 'axis', 'limit', 'allowed', 'old',
                            'travel', 'true_max', 'efficiency'}
        # random directions are never a single axis: "combined", with their kind
        assert run['axis'] == 'combined'
        assert run['kind'] in ('translation', 'rotation', 'combined')
        assert 0.0 <= run['payload_kg'] <= 120000.0
