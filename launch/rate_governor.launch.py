"""
Launch the rate governor with a parameter file; it publishes its URDF as robot_description.

Arguments: ``config`` (default: the bundled SRMS 32K file), ``overlay`` (params files applied
after it, comma-separated: a fitted ``brakes.yaml``), ``mode`` (empty: the file's),
``namespace``, ``use_sim_time``, ``urdf`` (empty: the bundled SRMS URDF), ``stamped``,
``tuning`` (empty: the file's, else locked; ``open`` lets safety parameters change at run time).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def governor_node(context, **extra):
    """Return the rate_governor Node action for the launch arguments in ``context``."""
    from rms_rate_governor.ros.launch_support import governor_overrides, parameter_files

    files = parameter_files(LaunchConfiguration('config').perform(context),
                            LaunchConfiguration('overlay').perform(context))
    overrides = governor_overrides(LaunchConfiguration('mode').perform(context),
                                   LaunchConfiguration('use_sim_time').perform(context),
                                   LaunchConfiguration('urdf').perform(context),
                                   LaunchConfiguration('stamped').perform(context),
                                   LaunchConfiguration('tuning').perform(context))
    return Node(package='rms_rate_governor', executable='rate_governor', name='rate_governor',
                namespace=LaunchConfiguration('namespace').perform(context), output='screen',
                parameters=files + [overrides], **extra)


def declare_arguments():
    """Return the launch arguments of the governor."""
    share = get_package_share_directory('rms_rate_governor')
    return [
        DeclareLaunchArgument('config', default_value=os.path.join(share, 'config',
                                                                   'srms_32k.yaml'),
                              description='rate_governor parameter file'),
        DeclareLaunchArgument('overlay', default_value='',
                              description='params files applied after config, comma-separated '
                                          '(e.g. the brakes.yaml of rms_brake_fit)'),
        DeclareLaunchArgument('mode', default_value='',
                              description='proportional | full_deflection | clip; empty: the '
                                          "config file's"),
        DeclareLaunchArgument('namespace', default_value='', description='namespace'),
        DeclareLaunchArgument('use_sim_time', default_value='false', description='use /clock'),
        DeclareLaunchArgument('urdf', default_value='',
                              description='arm URDF; empty: the bundled SRMS URDF'),
        DeclareLaunchArgument('stamped', default_value='',
                              description='TwistStamped in and out: true | false; empty: the '
                                          "config file's"),
        DeclareLaunchArgument('tuning', default_value='',
                              description='locked | open (safety parameters can change at run '
                                          "time); empty: the config file's, else locked"),
    ]


def generate_launch_description():
    """Return the launch description."""
    return LaunchDescription(declare_arguments() + [
        OpaqueFunction(function=lambda context: [governor_node(context)]),
    ])
