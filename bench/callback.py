"""
The governor's command callback in the process, back to back and with idle gaps between calls.

``.venv/bin/python bench/callback.py``: a ``RateGovernorNode`` (stamped, the SRMS 32K
configuration) in this process, fed 1,500 random stick commands per gap by calling its command
callback directly (both publications and any diagnostics included), with 0, 1 and 10 ms of sleep
between calls. It shows what a command costs when it finds the process asleep, as at 100 Hz.
Prints one JSON object. Never run by the tests.
"""

import json
import sys
import time

from geometry_msgs.msg import TwistStamped
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rms_rate_governor.core.params import load_yaml_parameters
from rms_rate_governor.core.resources import data_path
from rms_rate_governor.ros.node import RateGovernorNode
from sensor_msgs.msg import JointState

# the paper's configuration 2 [rad]
CONFIG_2 = [-0.8378, 2.0595, -2.0595, -0.4538, -0.6807, 0.0524]
SCALE = np.array([0.1, 0.1, 0.1, 0.02, 0.02, 0.02])


def main(n: int = 1500) -> int:
    """Time the callback for each gap and print the medians and p99s [us]."""
    rclpy.init()
    values = load_yaml_parameters(data_path('config', 'srms_32k.yaml'))
    values['stamped'] = True
    node = RateGovernorNode(parameter_overrides=[Parameter(k, value=v)
                                                 for k, v in values.items()])
    joints = JointState()
    joints.name = list(node.config.joint_names)
    joints.position = CONFIG_2
    node._on_joint_state(joints)
    rng = np.random.default_rng(1)
    result = {}
    for gap in (0.0, 0.001, 0.01):
        times = []
        for _ in range(n):
            if gap:
                time.sleep(gap)
            node.monitor.receipt = node._now()      # the joint state stays fresh
            stick = rng.uniform(-1.0, 1.0, 6) * rng.integers(0, 2, 6) * SCALE
            msg = TwistStamped()
            t = msg.twist
            t.linear.x, t.linear.y, t.linear.z = (float(x) for x in stick[:3])
            t.angular.x, t.angular.y, t.angular.z = (float(x) for x in stick[3:])
            msg.header.stamp = node.get_clock().now().to_msg()
            start = time.perf_counter()
            node._on_command(msg, None)
            times.append((time.perf_counter() - start) * 1e6)
        result[f'gap_{gap * 1e3:g}ms'] = {
            'median_us': float(np.median(times)), 'p99_us': float(np.percentile(times, 99))}
        print(f'gap {gap * 1e3:g} ms: median {np.median(times):.0f} us, '
              f'p99 {np.percentile(times, 99):.0f} us', flush=True)
    print(json.dumps(result))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
