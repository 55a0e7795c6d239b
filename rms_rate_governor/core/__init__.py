"""
Core layer: the governor's law and its estimators, numpy in and numpy out.

:mod:`.params` (the parameter contract), :mod:`.model` (kinematics through pinocchio),
:mod:`.governor` (the law: stick, modes, caps, final check), :mod:`.paper` and
:mod:`.braked_stop` (the two estimators; compiled kernels in :mod:`.kernels` and
:mod:`.stop_kernel`), :mod:`.mass`, :mod:`.paper_tables`, :mod:`.resources` and :mod:`.warm`.
Imports nothing of the other layers, nor rclpy, MuJoCo or rosbags; the one ROS package it may
use is ``ament_index_python``, and only to find the installed data files when it is there
(:mod:`.resources`).
"""
