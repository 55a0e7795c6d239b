"""
ROS layer: the node shell around the core (:mod:`.node`) and the launch files' logic.

:mod:`.launch_support` holds what the files in ``launch/`` compute, as plain functions the tests
call without the ``launch`` package. Uses the core only.
"""
