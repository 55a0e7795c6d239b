"""
Bag layer: the rosbag2 tools, on the core.

:mod:`.rosbag` (reading and writing rosbag2 files), :mod:`.session` (the scripted
hand-controller session), :mod:`.generate` (the bundled bags' generator), :mod:`.replay` (play
and record over DDS: the one module here that imports rclpy) and :mod:`.report` (what a
recorded run did).
"""
