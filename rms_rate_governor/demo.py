"""
``rms_governor_demo``: the governor on the SRMS with the 32K payload, driven live.

Starts ``rate_governor`` as its own process, then plays the scripted hand-controller sweep
(:mod:`rms_rate_governor.sweep`) into it at 25 Hz while integrating the arm's joints under the
governed commands, and prints commanded, governed and maximum safe speeds twice a second.
"""

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import Twist, TwistStamped
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from . import sweep
from .governor import build_governor
from .params import build_config, load_yaml_parameters
from .rate_limit import damped_pinv
from .resources import data_path

START_DEGREES = (-90.0, 90.0, -71.0, 0.0, 0.0, 0.0)
PERIOD = 0.04


def _vec(t) -> np.ndarray:
    return np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z])


class DemoDriver(Node):
    """
    The operator and the arm: publishes the script and the integrated joint states.

    :param governor: a core governor, used only for its kinematics (joint integration)
    :param q0: initial joint positions [rad]
    """

    def __init__(self, governor, q0):
        super().__init__('rms_demo_driver')
        self.arm = governor.arm
        self.names = list(governor.config.joint_names)
        self.q = np.array(q0, dtype=float)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.js_pub = self.create_publisher(JointState, 'joint_states', 10)
        self.cmd_pub = self.create_publisher(Twist, '/rate_governor/cmd_in', qos)
        self.create_subscription(Twist, '/rate_governor/cmd_out', self._on_out, qos)
        self.create_subscription(TwistStamped, '/rate_governor/max_safe_twist',
                                 self._on_limit, qos)
        self.out = np.zeros(6)
        self.limit = np.zeros(6)
        self.outputs = []
        self.limits = []
        self.t0 = None
        self.rows = []

    def _on_out(self, msg):
        self.out = _vec(msg)
        self.outputs.append(self.out)

    def _on_limit(self, msg):
        self.limit = _vec(msg.twist)
        self.limits.append(self.limit)

    def publish_joints(self):
        """Publish the current joint state."""
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = self.names
        msg.position = [float(x) for x in self.q]
        self.js_pub.publish(msg)

    def tick(self, t: float, dt: float):
        """Integrate the last governed twist, publish joints and the next command."""
        jac = self.arm.state(self.q).jacobian
        self.q = self.q + dt * (damped_pinv(jac, 1e-6) @ self.out)
        self.publish_joints()
        u = sweep.deflection(t)
        cmd = Twist()
        cmd.linear.x, cmd.linear.y, cmd.linear.z = (float(x) for x in u[:3])
        cmd.angular.x, cmd.angular.y, cmd.angular.z = (float(x) for x in u[3:])
        self.cmd_pub.publish(cmd)
        self.rows.append((t, u, self.out.copy(), self.limit.copy()))


def _row(t, u, out, limit) -> str:
    k, _ = sweep.segment_at(t)
    stick = ' '.join(f'{x:+.2f}' for x in u)
    return (f'{t:5.1f}  {sweep.SEGMENTS[k].name:<22} {stick}  '
            f'{np.linalg.norm(out[:3]):8.4f} {math.degrees(np.linalg.norm(out[3:])):7.3f}  '
            f'{np.linalg.norm(limit[:3]):8.4f} {math.degrees(np.linalg.norm(limit[3:])):7.3f}')


def main(argv=None) -> int:
    """Run the demo."""
    parser = argparse.ArgumentParser(prog='rms_governor_demo', description=__doc__.split('\n')[1])
    parser.add_argument('--config', default=data_path('config', 'srms_32k.yaml'))
    parser.add_argument('--mode', default='full_deflection')
    parser.add_argument('--duration', type=float, default=sweep.duration())
    args = parser.parse_args(argv)
    exe = shutil.which('rate_governor', path=os.path.dirname(sys.executable)) or \
        shutil.which('rate_governor')
    governor_proc = subprocess.Popen([exe, '--ros-args', '--params-file', args.config,
                                      '-p', f'mode:={args.mode}'])
    governor = build_governor(build_config(load_yaml_parameters(args.config)))
    rclpy.init()
    driver = DemoDriver(governor, np.radians(START_DEGREES))
    executor = SingleThreadedExecutor()
    executor.add_node(driver)
    try:
        deadline = time.monotonic() + 30.0
        while (driver.cmd_pub.get_subscription_count() == 0 or
               driver.count_publishers('/rate_governor/cmd_out') == 0):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline or governor_proc.poll() is not None:
                print('rms_governor_demo: the governor did not come up', file=sys.stderr)
                return 1
        print(f'mode {args.mode}; {args.config}')
        print(f'{"t s":>5}  {"segment":<22} {"stick x y z roll pitch yaw":<35}'
              f'{"gov m/s":>8} {"deg/s":>7}  {"safe m/s":>8} {"deg/s":>7}')
        start = time.monotonic()
        next_tick, printed = start, -1.0
        while True:
            now = time.monotonic()
            t = now - start
            if t > args.duration:
                break
            if now >= next_tick:
                driver.tick(t, PERIOD)
                next_tick += PERIOD
                if t - printed >= 0.5:
                    print(_row(*driver.rows[-1]), flush=True)
                    printed = t
            executor.spin_once(timeout_sec=max(0.0, next_tick - time.monotonic()))
        # The governor publishes each output and its limit as a pair, in order.
        over = sum(1 for out, lim in zip(driver.outputs, driver.limits)
                   if np.linalg.norm(out[:3]) > 1.001 * np.linalg.norm(lim[:3]) + 1e-12 or
                   np.linalg.norm(out[3:]) > 1.001 * np.linalg.norm(lim[3:]) + 1e-12)
        print(f'{len(driver.rows)} commands, {len(driver.outputs)} outputs, {over} above the '
              f'safe speed; '
              f'final joints [deg]: {np.round(np.degrees(driver.q), 2).tolist()}')
    except KeyboardInterrupt:
        pass
    finally:
        executor.remove_node(driver)
        driver.destroy_node()
        rclpy.try_shutdown()
        governor_proc.send_signal(signal.SIGINT)
        governor_proc.wait(10)
    return 0


if __name__ == '__main__':
    sys.exit(main())
