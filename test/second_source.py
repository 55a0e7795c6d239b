"""
A second command source on ``/rate_governor/cmd_in``, as its own process, for test_safety_node.

It publishes ``[0.5, 0, 0, 0, 0, 0]`` at 20 Hz, prints ``matched`` once the governor's
subscription matches it, and on SIGINT destroys its node (so the governor's graph loses the
publisher at once) and exits 0.
"""

import sys

from geometry_msgs.msg import Twist
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy


def main() -> int:
    """Publish until interrupted."""
    rclpy.init()
    node = rclpy.create_node('second_operator')
    pub = node.create_publisher(Twist, '/rate_governor/cmd_in',
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    said = []

    def tick():
        msg = Twist()
        msg.linear.x = 0.5
        pub.publish(msg)
        if not said and pub.get_subscription_count() > 0:
            said.append(True)
            print('matched', flush=True)

    node.create_timer(0.05, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
