"""The compiled kernels against independent numpy oracles written here, in the test."""

import json
import subprocess
import sys

from helpers import CONFIG_2, random_reachable, REPO, srms_governor
import numpy as np
import pytest

from rms_rate_governor.core import kernels


def damped_pinv(jac, damping):
    """Oracle: ``V diag(s / (s^2 + damping^2)) U^T`` through numpy's SVD."""
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    return (vt.T * (s / (s * s + damping * damping))) @ u.T


def estimate(state, xi, torques, base, payload, d, a, jinv):
    """Oracle: the paper's section II in numpy, with the mass module's parallel axes."""
    qdot = jinv @ xi
    residual = np.linalg.norm(state.jacobian @ qdot - xi) / np.linalg.norm(xi)
    signs = np.sign(qdot)
    signs[np.abs(qdot) <= 1e-9 * np.max(np.abs(qdot))] = 0.0
    brake = -torques * signs
    wrench = jinv.T @ brake
    out = {'joint_rates': qdot, 'residual': residual, 'brake': brake, 'wrench': wrench}
    out.update(dict.fromkeys(('f_max', 't_max', 'inertia_base', 'inertia_payload',
                              't_end_linear', 't_end_angular', 'v_max', 'w_max'), np.nan))

    def ramp(load, limit, m1, m2):
        if not load > 0.0:
            return 0.0, np.nan
        t_end = np.sqrt(3.0 * limit * m1 * m2 / ((m1 + m2) * load))
        return 0.5 * load * t_end * (1.0 / m1 + 1.0 / m2), t_end

    v, w = xi[:3], xi[3:]
    if np.linalg.norm(v) > 0.0:
        out['f_max'] = -wrench[:3] @ v / np.linalg.norm(v)
        out['v_max'], t_end = ramp(out['f_max'], d, base.mass, payload.mass)
        out['t_end_linear'] = t_end if out['v_max'] > 0.0 else np.nan
    if np.linalg.norm(w) > 0.0:
        w_hat = w / np.linalg.norm(w)
        out['t_max'] = -wrench[3:] @ w_hat
        out['inertia_base'] = base.inertia_about(state.tip_in_base,
                                                 state.rot_base_command @ w_hat)
        out['inertia_payload'] = payload.inertia_about(np.zeros(3),
                                                       state.rot_tool_command @ w_hat)
        out['w_max'], t_end = ramp(out['t_max'], a, out['inertia_base'], out['inertia_payload'])
        out['t_end_angular'] = t_end if out['w_max'] > 0.0 else np.nan
    return out


@pytest.mark.parametrize('shape', [(6, 6), (6, 7), (6, 5), (3, 6)])
def test_damped_pinv_equals_the_svd_one(shape):
    rng = np.random.default_rng(7)
    for _ in range(50):
        # singular values spread over six decades, down to near-singular
        u, _ = np.linalg.qr(rng.normal(size=(shape[0], shape[0])))
        v, _ = np.linalg.qr(rng.normal(size=(shape[1], shape[1])))
        k = min(shape)
        s = 10.0 ** rng.uniform(-6, 1, k)
        jac = u[:, :k] @ np.diag(s) @ v[:, :k].T
        for damping in (1e-6, 1e-2):
            expected = damped_pinv(jac, damping)
            got = kernels.damped_pinv(jac, damping)
            np.testing.assert_allclose(got, expected, rtol=0,
                                       atol=1e-9 * np.max(np.abs(expected)))


def test_the_governors_estimate_equals_the_numpy_oracle():
    governor = srms_governor(estimator='paper')
    cfg = governor.config
    rng = np.random.default_rng(11)
    for _ in range(100):
        q = random_reachable(governor.arm, rng)
        state = governor.arm.state(q)
        jinv = kernels.damped_pinv(state.jacobian, cfg.singularity_damping)
        direction = rng.normal(size=6) * rng.integers(0, 2, 6)
        if not direction.any():
            direction[0] = 1.0
        fast = governor.allowed(state, jinv, direction).estimate
        ref = estimate(state, direction, cfg.brake_torques, cfg.base, cfg.payload,
                       cfg.stop_distance, cfg.stop_angle, jinv)
        np.testing.assert_allclose(fast.joint_rates, ref['joint_rates'], rtol=1e-12,
                                   atol=1e-15)
        np.testing.assert_allclose(fast.wrench, ref['wrench'], rtol=1e-10, atol=1e-9)
        np.testing.assert_array_equal(fast.brake, ref['brake'])
        for name in ('residual', 'f_max', 't_max', 'inertia_base', 'inertia_payload',
                     't_end_linear', 't_end_angular', 'v_max', 'w_max'):
            np.testing.assert_allclose(getattr(fast, name), ref[name], rtol=1e-10,
                                       atol=1e-12, err_msg=name)


def test_the_relative_kinematics_match_pinocchio_frames():
    governor = srms_governor()
    arm = governor.arm
    state = arm.state(CONFIG_2)
    o_base, o_tool, o_cmd = arm.placements(CONFIG_2)
    np.testing.assert_allclose(state.tip_in_base,
                               o_base.rotation.T @ (o_tool.translation - o_base.translation),
                               atol=1e-12)
    np.testing.assert_allclose(state.rot_base_command, o_base.rotation.T @ o_cmd.rotation,
                               atol=1e-12)
    np.testing.assert_allclose(state.rot_tool_command, o_tool.rotation.T @ o_cmd.rotation,
                               atol=1e-12)


_AFTER_WARM = """
import json, math, sys
import numpy as np
sys.path.insert(0, 'test')
from helpers import srms_governor
from rms_rate_governor.core import kernels
from rms_rate_governor.core import stop_kernel
from rms_rate_governor.core.governor import JointStateMonitor


def loaded():
    return {f'{m.__name__}.{n}': len(f.overloads) for m in (kernels, stop_kernel)
            for n, f in vars(m).items() if hasattr(f, 'overloads')}


governors = [srms_governor(mode=mode, estimator=sys.argv[1])
             for mode in ('proportional', 'full_deflection', 'clip')]
for gov in governors:
    gov.warm()
before = loaded()
rng = np.random.default_rng(3)
monitor = JointStateMonitor(governors[0].config.joint_names, 1.0)
kinds = set()
for k in range(600 if sys.argv[1] == 'paper' else 120):
    gov = governors[k % len(governors)]
    q = rng.uniform(gov.arm.lower, gov.arm.upper)
    if k % 4 == 0:
        q[4] = math.copysign(math.pi / 2, q[4])
    monitor.update(list(gov.config.joint_names), q.tolist(), None, 0.0)
    cmd = rng.uniform(-1.3, 1.3, 6) * rng.integers(0, 2, 6) * [0.1, 0.1, 0.1, 0.02, 0.02, 0.02]
    kinds.add(gov.step(monitor.q, tuple(cmd.tolist())).reason.split(' (')[0])
after = loaded()
print(json.dumps(sorted(kinds)))
assert after == before, {n: (before.get(n), c) for n, c in after.items() if before.get(n) != c}
"""


@pytest.mark.parametrize('estimator', ['paper', 'braked_stop'])
def test_after_warm_no_command_meets_a_kernel_still_on_disk(estimator):
    # numba loads a kernel from its cache on its first call, tens of ms: a stall of the command
    # that meets it. In a fresh process, after Governor.warm, commands of every kind (governed,
    # limited, refused, unreachable, released) load none.
    out = subprocess.run([sys.executable, '-c', _AFTER_WARM, estimator], cwd=REPO,
                         capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stdout + out.stderr
    kinds = json.loads(out.stdout.splitlines()[-1])
    for kind in ('within limits', 'limited by', 'direction not reachable', 'no motion commanded'):
        assert any(k.startswith(kind) for k in kinds), (kind, kinds)
