"""
Launch the rate governor with a parameter file, and publish its URDF as robot_description.

Arguments: ``config`` (default: the bundled SRMS 32K file), ``mode`` (empty: the file's),
``namespace``, ``use_sim_time``, ``urdf`` (default: the bundled SRMS URDF).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    config = LaunchConfiguration('config').perform(context)
    mode = LaunchConfiguration('mode').perform(context)
    urdf = LaunchConfiguration('urdf').perform(context)
    sim = LaunchConfiguration('use_sim_time').perform(context).lower() in ('true', '1')
    namespace = LaunchConfiguration('namespace').perform(context)
    with open(urdf, encoding='utf-8') as stream:
        description = stream.read()
    overrides = {'use_sim_time': sim, 'urdf_file': urdf}
    if mode:
        overrides['mode'] = mode
    return [
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             namespace=namespace, output='screen',
             parameters=[{'robot_description': description, 'use_sim_time': sim}]),
        Node(package='rms_rate_governor', executable='rate_governor', name='rate_governor',
             namespace=namespace, output='screen', parameters=[config, overrides]),
    ]


def generate_launch_description():
    """Return the launch description."""
    share = get_package_share_directory('rms_rate_governor')
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=os.path.join(share, 'config',
                                                                   'srms_32k.yaml'),
                              description='rate_governor parameter file'),
        DeclareLaunchArgument('mode', default_value='',
                              description='proportional | full_deflection | clip; empty: the '
                                          "config file's"),
        DeclareLaunchArgument('namespace', default_value='', description='namespace'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='use /clock'),
        DeclareLaunchArgument('urdf', default_value=os.path.join(share, 'urdf', 'srms.urdf'),
                              description='arm URDF, also published as robot_description'),
        OpaqueFunction(function=_nodes),
    ])
