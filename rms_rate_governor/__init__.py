"""
Payload rate governor for zero-g manipulators (Ross and McDermott, and an integrated stop).

The package is five parts in layers; ``.importlinter`` states the rules and ``make lint`` and
``make test`` check them:

- :mod:`.core`: the law and its estimators (numpy, numba, pinocchio; no ROS, no MuJoCo, no
  rosbag2). Everything else is built on it.
- :mod:`.ros`: the node shell, ``rate_governor`` (rclpy), and the logic of the launch files.
- :mod:`.bags`: rosbag2 files: the bundled session's generator, the replay (rclpy) and the
  report.
- :mod:`.sim`: the MuJoCo braking simulator and its campaigns, ``rms_brake_sim``.
- :mod:`.tools`: command-line tools over the parts: ``rms_rate_limit``,
  ``rms_governor_demo``, ``rms_brake_fit`` and ``rms_make_brake_tests``.

``ros``, ``bags`` and ``sim`` use ``core`` and not each other; ``tools`` may use any of them.
Only ``ros`` and ``bags.replay`` import rclpy.
"""
