"""The node in-process with real rclpy: overrides, set_parameters, governed commands."""

import math
import time

from helpers import CONFIG_1, srms_governor
import numpy as np
from probe import Probe
import pytest
import rclpy
from rclpy.parameter import Parameter

from rms_rate_governor.node import RateGovernorNode
from rms_rate_governor.params import ParameterError


@pytest.fixture
def context():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def make_node(context, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return RateGovernorNode(context=context, parameter_overrides=params)


def test_parameter_overrides_and_descriptors(context):
    node = make_node(context, mode='clip', stop_distance=0.3)
    try:
        assert node.config.mode == 'clip' and node.config.stop_distance == 0.3
        desc = node.describe_parameter('stop_distance')
        assert '[m]' in desc.description and desc.floating_point_range[0].step == 0.0
        assert node.describe_parameter('joint_names').read_only
    finally:
        node.destroy_node()


def test_publishes_its_urdf_as_robot_description(context):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    node = make_node(context, publish_robot_description=True)
    listener = rclpy.create_node('description_listener', context=context)
    got = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    # subscribed after the publication: transient local delivers it anyway
    listener.create_subscription(String, 'robot_description', lambda m: got.append(m.data),
                                 latched)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    try:
        end = time.monotonic() + 5.0
        while not got and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert got and '<robot name="srms">' in got[0]
    finally:
        executor.remove_node(listener)
        listener.destroy_node()
        node.destroy_node()


def test_invalid_override_refuses_to_start(context):
    with pytest.raises(ParameterError, match='all zero'):
        make_node(context, brake_torques=[0.0] * 6)


def test_set_parameters_accepted_and_rejected(context):
    node = make_node(context)
    try:
        before = node.config
        result = node.set_parameters([Parameter('brake_torques', value=[0.0] * 6)])[0]
        assert not result.successful and 'all zero' in result.reason
        assert node.config is before
        result = node.set_parameters([Parameter('stop_distance', value=-1.0)])[0]
        assert not result.successful and node.config is before
        result = node.set_parameters([Parameter('joint_names', value=['a', 'b'])])[0]
        assert not result.successful and 'read-only' in result.reason
        result = node.set_parameters([Parameter('mode', value='warp')])[0]
        assert not result.successful and 'not one of' in result.reason
        # Atomically: a valid and an invalid change together -> neither is applied.
        result = node.set_parameters_atomically([Parameter('stop_distance', value=0.3),
                                                 Parameter('payload_mass', value=-1.0)])
        assert not result.successful and node.config.stop_distance == before.stop_distance
        assert node.get_parameter('stop_distance').value == before.stop_distance
        result = node.set_parameters([Parameter('stop_distance', value=0.3)])[0]
        assert result.successful and node.config.stop_distance == 0.3
        assert node.governor.config is node.config
    finally:
        node.destroy_node()


def test_commands_are_governed_and_changes_take_effect_on_the_next(context):
    node = make_node(context, mode='proportional')
    probe = Probe(context)
    probe.executor.add_node(node)
    try:
        probe.q = list(CONFIG_1)
        assert probe.wait_for(lambda: node.monitor.q is not None, 5.0)
        out = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
        expected = srms_governor(mode='proportional').step(CONFIG_1, [0.5, 0, 0, 0, 0, 0])
        np.testing.assert_allclose(out, expected.twist, rtol=1e-9, atol=1e-15)
        assert probe.wait_for(lambda: probe.limits, 3.0)
        _, limit = probe.limits[-1]
        np.testing.assert_allclose(limit, expected.max_safe, rtol=1e-9, atol=1e-15)
        # Four times the stop distance doubles the paper's safe speed.
        assert node.set_parameters([Parameter('stop_distance', value=4 * 0.6096)])[0].successful
        out2 = probe.command_and_wait([0.5, 0, 0, 0, 0, 0])
        assert out2[0] == pytest.approx(2.0 * out[0], rel=1e-9)
        # Diagnostics carry the numbers (the next periodic message, after the change).
        seen = len(probe.diagnostics)
        for _ in range(60):
            probe.command([0.5, 0, 0, 0, 0, 0])
            probe.spin_for(0.05)
            if len(probe.diagnostics) > seen:
                break
        level, message, values = probe.diagnostics[-1][1:]
        assert level == 0 and values['mode'] == 'proportional'
        assert float(values['v_max_m_s']) == pytest.approx(2.0 * expected.v_max, rel=1e-4)
        assert math.isnan(float(values['w_max_rad_s']))
    finally:
        probe.executor.remove_node(node)
        probe.destroy()
        node.destroy_node()
