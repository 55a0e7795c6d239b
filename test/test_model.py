"""ArmModel: the relative Jacobian against finite differences, reduced models, errors."""

from helpers import chain_urdf, random_reachable, SRMS_JOINTS
import numpy as np
import pinocchio as pin
import pytest

from rms_rate_governor.core.model import ArmModel, ModelError
from rms_rate_governor.core.resources import data_path


SRMS = open(data_path('urdf', 'srms.urdf')).read()


def finite_difference_jacobian(arm, q, h=1e-6):
    """Central differences of the tool pose relative to the base, in command-frame axes."""
    o_base, _, o_cmd = arm.placements(q)
    r_base_cmd = o_base.rotation.T @ o_cmd.rotation
    jac = np.zeros((6, arm.n))
    for i in range(arm.n):
        dq = np.zeros(arm.n)
        dq[i] = h
        p_plus, r_plus = arm.relative_pose(q + dq)
        p_minus, r_minus = arm.relative_pose(q - dq)
        v_base = (p_plus - p_minus) / (2 * h)
        w_base = pin.log3(r_plus @ r_minus.T) / (2 * h)
        jac[:3, i] = r_base_cmd.T @ v_base
        jac[3:, i] = r_base_cmd.T @ w_base
    return jac


@pytest.mark.parametrize('seed', [0, 1, 2, 3, 4])
def test_srms_jacobian_matches_finite_differences(seed):
    arm = ArmModel(SRMS, SRMS_JOINTS, 'orbiter', 'ee_tip', 'orbiter_body')
    q = random_reachable(arm, np.random.default_rng(seed))
    np.testing.assert_allclose(arm.state(q).jacobian, finite_difference_jacobian(arm, q),
                               atol=1e-6, rtol=1e-6)


def test_jacobian_relative_to_a_moving_base_in_the_tool_frame():
    # Base frame on link1 (moves with j0 and j1) and commands in the tool's own axes.
    urdf = chain_urdf([('revolute', '0 0 1', '0 0 0'), ('revolute', '0 1 0', '0 0 0.4'),
                       ('revolute', '0 1 0', '0.8 0 0'), ('revolute', '1 0 0', '0.7 0 0.1'),
                       ('revolute', '0 0 1', '0.2 0 0')])
    names = [f'j{k}' for k in range(5)]
    arm = ArmModel(urdf, names, 'link1', 'tool', 'tool')
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = rng.uniform(-2.5, 2.5, 5)
        jac = arm.state(q).jacobian
        np.testing.assert_allclose(jac, finite_difference_jacobian(arm, q), atol=1e-6)
        # Joints before the base move base and tool together: no relative motion.
        np.testing.assert_allclose(jac[:, :2], 0.0, atol=1e-12)


def test_srms_stowed_tip_and_command_frame():
    arm = ArmModel(SRMS, SRMS_JOINTS, 'orbiter', 'ee_tip', 'orbiter_body')
    p, r = arm.relative_pose(np.zeros(6))
    np.testing.assert_allclose(p, np.array([1282.5, -108.0, 444.765]) * 0.0254, atol=1e-6)
    np.testing.assert_allclose(r, np.eye(3), atol=1e-12)
    # orbiter_body is orbiter turned 180 deg about Y: a +x command moves the tip toward -Xo.
    jac = arm.state(np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0])).jacobian
    qdot = np.linalg.solve(jac, np.array([1.0, 0, 0, 0, 0, 0]))
    _, _, o_cmd = arm.placements(np.zeros(6))
    np.testing.assert_allclose(o_cmd.rotation @ (jac[:3] @ qdot), [-1.0, 0.0, 0.0], atol=1e-9)


def test_other_joints_are_locked_and_order_is_the_parameters():
    urdf = chain_urdf([('revolute', '0 0 1', '0 0 0'), ('revolute', '0 1 0', '0 0 0.4'),
                       ('revolute', '0 1 0', '0.8 0 0'), ('continuous', '1 0 0', '0.7 0 0')])
    arm = ArmModel(urdf, ['j3', 'j0', 'j2'], 'base', 'tool', 'base')
    assert arm.n == 3 and arm.continuous == [True, False, False]
    q = np.array([0.4, -0.7, 1.1])
    np.testing.assert_allclose(arm.state(q).jacobian, finite_difference_jacobian(arm, q),
                               atol=1e-6)


def test_errors_name_the_problem():
    with pytest.raises(ModelError, match=r"joints \['elbow'\] are not in the URDF"):
        ArmModel(SRMS, ['shoulder_yaw', 'elbow'], 'orbiter', 'ee_tip', 'orbiter_body')
    with pytest.raises(ModelError, match="tool_frame 'gripper' is not a frame"):
        ArmModel(SRMS, SRMS_JOINTS, 'orbiter', 'gripper', 'orbiter_body')
    with pytest.raises(ModelError, match='duplicates'):
        ArmModel(SRMS, ['wrist_roll', 'wrist_roll'], 'orbiter', 'ee_tip', 'orbiter_body')
    with pytest.raises(ModelError, match='cannot parse the URDF'):
        ArmModel('<robot name="x"><link', SRMS_JOINTS, 'orbiter', 'ee_tip', 'orbiter_body')
    arm = ArmModel(SRMS, SRMS_JOINTS, 'orbiter', 'ee_tip', 'orbiter_body')
    with pytest.raises(ModelError, match=r'q.shape=\(5,\)'):
        arm.state(np.zeros(5))
