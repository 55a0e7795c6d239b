"""
launch_testing: ``replay.launch.py`` replays each bundled bag through the governor.

Needs a full ROS 2 install (launch, launch_ros, launch_testing); elsewhere the module is skipped
and ``test_replay.py`` runs the same scenarios with the processes started directly. Run it with
``launch_test test/test_replay_launch.py`` or ``colcon test``.
"""

import os
import sys
import tempfile
import time
import unittest

import pytest

launch_testing = pytest.importorskip(
    'launch_testing', reason='launch_testing is not installed (it needs a full ROS 2 install); '
    'test_replay.py runs the same scenarios without it')

from ament_index_python.packages import get_package_share_directory  # noqa: E402, I100
from launch import LaunchDescription  # noqa: E402
from launch.actions import IncludeLaunchDescription  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
import launch_testing.actions  # noqa: E402
import launch_testing.asserts  # noqa: E402
import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from rms_rate_governor.bags import generate as bag_gen  # noqa: E402, I100
from rms_rate_governor.bags.report import analyse, load  # noqa: E402
from rms_rate_governor.core.governor import build_governor  # noqa: E402
from rms_rate_governor.core.params import build_config, load_yaml_parameters  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)
from replay_checks import change_effect, mode_law_violations  # noqa: E402, I100

CHANGE_AT = 30.0
RATE = '2.0'


# each bag's arm
CONFIGS = {'srms_32k_session': 'srms_32k.yaml', 'faults': 'srms_32k.yaml',
           'ssrms_20t_session': 'ssrms_20t.yaml'}


def config_of(bag_name):
    return os.path.join(get_package_share_directory('rms_rate_governor'), 'config',
                        CONFIGS[bag_name])


def governor(bag_name='srms_32k_session', **overrides):
    values = load_yaml_parameters(config_of(bag_name))
    values.update(overrides)
    return build_governor(build_config(values))


@pytest.mark.launch_test
@launch_testing.parametrize('bag_name', ['srms_32k_session', 'faults', 'ssrms_20t_session'])
def generate_test_description(bag_name):
    share = get_package_share_directory('rms_rate_governor')
    output = os.path.join(tempfile.mkdtemp(prefix='rms_replay_launch_'), bag_name)
    replay = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(share, 'launch', 'replay.launch.py')),
        launch_arguments={'bag': os.path.join(share, 'bags', bag_name), 'output': output,
                          'rate': RATE, 'config': config_of(bag_name),
                          # the 32K session changes the brakes mid-run
                          'tuning': 'open' if bag_name == 'srms_32k_session' else ''}.items())
    return LaunchDescription([replay, launch_testing.actions.ReadyToTest()]), {
        'output': output}


class TestDuringReplay(unittest.TestCase):

    def test_replay_finishes_and_parameters_change_mid_run(self, bag_name, output, proc_info):
        rclpy.init()
        node = rclpy.create_node('replay_launch_test')
        try:
            if bag_name == 'srms_32k_session':
                latest = []
                node.create_subscription(Clock, '/clock', lambda m: latest.append(
                    m.clock.sec + m.clock.nanosec * 1e-9), 10)
                target = bag_gen.T0_NS * 1e-9 + CHANGE_AT
                end = time.monotonic() + 180
                while not (latest and latest[-1] >= target) and time.monotonic() < end:
                    rclpy.spin_once(node, timeout_sec=0.01)
                client = AsyncParameterClient(node, 'rate_governor')
                self.assertTrue(client.wait_for_services(10.0))
                brakes = [4.0 * b for b in governor().config.brake_torques]
                future = client.set_parameters([Parameter('brake_torques', value=brakes)])
                rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
                self.assertTrue(future.result().results[0].successful)
            # replay.launch.py shuts everything down when the replay ends
            proc_info.assertWaitForShutdown(process='rms_bag_replay', timeout=240)
            self.assertTrue(os.path.exists(os.path.join(output, 'metadata.yaml')))
        finally:
            node.destroy_node()
            rclpy.shutdown()


@launch_testing.post_shutdown_test()
class TestRecordedOutput(unittest.TestCase):

    def test_processes_exited_cleanly(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)

    def test_never_above_the_safe_speed(self, output):
        report = analyse(load(output))
        self.assertGreater(report['outputs'], 400)
        self.assertEqual(report['above_safe'], 0)

    def test_mode_law(self, bag_name, output):
        data = load(output)
        bad, checked = mode_law_violations(data, governor(bag_name))
        self.assertGreater(checked, 200)
        self.assertEqual(bad, [])

    def test_dropout_gives_zero_within_0_6_s(self, bag_name, output):
        report = analyse(load(output))
        if bag_name != 'faults':
            self.assertEqual(report['dropouts'], [])
            return
        self.assertEqual(len(report['dropouts']), 1)
        self.assertIsNotNone(report['dropout_to_zero_s'][0])
        self.assertLessEqual(report['dropout_to_zero_s'][0], 0.6)

    def test_parameter_change_took_effect(self, bag_name, output):
        if bag_name != 'srms_32k_session':
            return
        brakes = [4.0 * b for b in governor().config.brake_torques]
        # the test process sets the change when /clock passes CHANGE_AT: allow 0.2 s for it
        early, late, wrong = change_effect(load(output), governor(),
                                           governor(brake_torques=brakes), CHANGE_AT + 0.1,
                                           bag_gen.T0_NS)
        self.assertEqual(wrong, [])
        self.assertGreater(early, 200)
        self.assertGreater(late, 200)
