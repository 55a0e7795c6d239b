"""A ROS probe for the governor: publishes joint states and commands, records what comes back."""

import gc
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from helpers import SRMS_JOINTS
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rms_rate_governor.ros.node import settle_heap
from sensor_msgs.msg import JointState

# probes alive: the test process's heap stays frozen while there is one
_alive = 0


def twist_tuple(msg):
    """Return (vx, vy, vz, wx, wy, wz) of a Twist or TwistStamped."""
    t = msg.twist if hasattr(msg, 'twist') else msg
    return (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)


def make_twist(values, stamped=False, frame='orbiter_body', stamp=None):
    """Return a Twist (or TwistStamped) with ``values`` = (vx, vy, vz, wx, wy, wz)."""
    msg = TwistStamped() if stamped else Twist()
    t = msg.twist if stamped else msg
    t.linear.x, t.linear.y, t.linear.z = (float(v) for v in values[:3])
    t.angular.x, t.angular.y, t.angular.z = (float(v) for v in values[3:])
    if stamped:
        msg.header.frame_id = frame
        if stamp is not None:
            msg.header.stamp = stamp
    return msg


class Probe:
    """
    Test-side node: a joint-state publisher on a timer, a command publisher, recorders.

    :param context: the rclpy context
    :param node_ns: namespace prefix of the governor's private topics ('/rate_governor')
    :param stamped: whether the governor uses TwistStamped
    """

    def __init__(self, context, node_ns='/rate_governor', stamped=False, name='probe'):
        global _alive
        # The probe keeps time for the tests: it streams commands and joint states at set
        # periods and times the answers. A full collection of the test process's heap (over
        # 300,000 objects once pinocchio, numba, MuJoCo and Dask are loaded) took up to 456 ms
        # in a suite run, longer than command_timeout: the governor then rightly timed the
        # stream out. So the probe settles the heap as the node does (and thaws it when the
        # last probe goes).
        if not _alive:
            settle_heap()
        _alive += 1
        self.node = rclpy.create_node(name, context=context)
        self.stamped = stamped
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        kind = TwistStamped if stamped else Twist
        self.js_pub = self.node.create_publisher(JointState, 'joint_states', 10)
        self.cmd_pub = self.node.create_publisher(kind, f'{node_ns}/cmd_in', qos)
        self.outputs = []
        self.limits = []
        self.limit_msgs = []
        self.diagnostics = []
        self.node.create_subscription(kind, f'{node_ns}/cmd_out', self._on_out, qos)
        self.node.create_subscription(TwistStamped, f'{node_ns}/max_safe_twist',
                                      self._on_limit, qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.names = list(SRMS_JOINTS)
        self.q = None
        self.positions_override = None
        self.velocities = None
        self.stamp_offset = 0.0
        # the stamp [s] of every joint state published, in order
        self.joint_stamps = []
        self.node.create_timer(0.04, self._publish_joints)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_out(self, msg):
        self.outputs.append((time.monotonic(), twist_tuple(msg), msg))

    def _on_limit(self, msg):
        self.limits.append((time.monotonic(), twist_tuple(msg)))
        self.limit_msgs.append(msg)

    def _on_diag(self, msg):
        # (receipt [s, monotonic], level, message, values, publication stamp [s, ROS time]):
        # the executor takes ready subscriptions in their order, not the messages' order, so a
        # message published before another can be taken after it; the stamp tells
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        for status in msg.status:
            if status.name.startswith('rate_governor'):
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics.append((time.monotonic(), status.level[0] if isinstance(
                    status.level, bytes) else status.level, status.message, values, stamp))

    def now(self):
        """Return the probe's ROS time [s] (the system clock, as the governor's)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _publish_joints(self):
        if self.q is None:
            return
        msg = JointState()
        now = self.node.get_clock().now()
        msg.header.stamp = (now - rclpy.duration.Duration(seconds=self.stamp_offset)).to_msg() \
            if self.stamp_offset else now.to_msg()
        msg.name = list(self.names)
        msg.position = [float(x) for x in (self.positions_override or self.q)]
        if self.velocities is not None:
            msg.velocity = [float(x) for x in self.velocities]
        self.js_pub.publish(msg)
        self.joint_stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    def spin_for(self, seconds):
        """Spin the probe for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_for(self, predicate, timeout=10.0):
        """Spin until ``predicate()`` is true; return whether it became true."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def wait_connected(self, timeout=20.0):
        """Wait until the governor's subscriptions and publications match the probe's."""
        return self.wait_for(lambda: self.cmd_pub.get_subscription_count() > 0 and
                             self.js_pub.get_subscription_count() > 0 and
                             self.node.count_publishers(
                                 self.cmd_pub.topic_name.replace('cmd_in', 'cmd_out')) > 0,
                             timeout)

    def wait_governing(self, timeout=10.0, values=(1e-3, 0, 0, 0, 0, 0)):
        """
        Command a small speed every 0.1 s until an answer is non-zero; return whether one was.

        ``wait_connected`` sees the governor's joint-state reader from the probe's writer, and
        discovery runs each way on its own: the reader can learn of the writer later, and it drops
        the best-effort joint states it gets before then. A non-zero output is the one sign from
        the governor's side that a joint state reached it. After it, this waits for the zero the
        governor publishes when commands stop: that comes after the answers to all of them, so
        none is left to pass for the answer to a later command.
        """
        def governed(since):
            return next((i for i in range(since, len(self.outputs))
                         if any(self.outputs[i][1])), None)

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            next_try = time.monotonic() + 0.1
            before = len(self.outputs)
            self.command(values)
            if self.wait_for(lambda: governed(before) is not None, 0.1):
                k = governed(before)
                return self.wait_for(lambda: any(not any(o[1]) for o in self.outputs[k + 1:]),
                                     3.0)
            self.spin_for(next_try - time.monotonic())
        return False

    def command(self, values, **kwargs):
        """Publish one command."""
        self.cmd_pub.publish(make_twist(values, self.stamped, **kwargs))

    def command_and_wait(self, values, timeout=3.0, **kwargs):
        """Publish one command and return the next output twist (or None)."""
        before = len(self.outputs)
        self.command(values, **kwargs)
        if self.wait_for(lambda: len(self.outputs) > before, timeout):
            return self.outputs[before][1]
        return None

    def destroy(self):
        """Destroy the probe node."""
        global _alive
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        _alive -= 1
        if not _alive:
            gc.unfreeze()
