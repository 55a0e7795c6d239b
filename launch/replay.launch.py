"""
Launch the rate governor, replay a bag through it and record its output.

Arguments: those of ``rate_governor.launch.py`` and ``bag`` (default: the bundled
``srms_32k_session``), ``output`` (the recorded bag, must not exist), ``rate``. The governor runs
on the bag's time (``use_sim_time`` true, ``/clock`` from the replay) with TwistStamped commands
(the bundled bags'). The bag's hand-controller topic is remapped to the governor's ``cmd_in``.
When the replay ends, everything shuts down.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, \
    RegisterEventHandler, SetLaunchConfiguration
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _load_governor_launch():
    """Import rate_governor.launch.py from this directory (launch files are not modules)."""
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'rate_governor.launch.py')
    spec = importlib.util.spec_from_file_location('rate_governor_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _actions(context):
    from rms_rate_governor.ros.launch_support import replay_arguments

    governor_launch = _load_governor_launch()
    namespace = LaunchConfiguration('namespace').perform(context)
    replay = Node(package='rms_rate_governor', executable='rms_bag_replay', output='screen',
                  arguments=replay_arguments(LaunchConfiguration('bag').perform(context),
                                             LaunchConfiguration('output').perform(context),
                                             LaunchConfiguration('rate').perform(context),
                                             namespace))
    return [
        governor_launch.governor_node(context),
        replay,
        RegisterEventHandler(OnProcessExit(target_action=replay,
                                           on_exit=[EmitEvent(event=Shutdown(
                                               reason='replay finished'))])),
    ]


def generate_launch_description():
    """Return the launch description."""
    share = get_package_share_directory('rms_rate_governor')
    governor_launch = _load_governor_launch()
    return LaunchDescription(governor_launch.declare_arguments() + [
        DeclareLaunchArgument('bag', default_value=os.path.join(share, 'bags',
                                                                'srms_32k_session'),
                              description='rosbag2 to replay'),
        DeclareLaunchArgument('output', default_value='replay_output',
                              description='recorded bag (a new directory)'),
        DeclareLaunchArgument('rate', default_value='1.0', description='playback rate'),
        SetLaunchConfiguration('use_sim_time', 'true'),
        SetLaunchConfiguration('stamped', 'true'),
        OpaqueFunction(function=_actions),
    ])
