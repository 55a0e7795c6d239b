"""The launch files' logic (launch_support) and the launch files' own structure."""

import ast
import os

import pytest

from rms_rate_governor.bags.replay import build_parser, parse_remaps
from rms_rate_governor.ros import launch_support

LAUNCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'launch')


def test_governor_overrides():
    assert launch_support.governor_overrides('', 'false', '') == {
        'use_sim_time': False, 'publish_robot_description': True}
    assert launch_support.governor_overrides('clip', 'True', '/x.urdf', 'true', 'open') == {
        'use_sim_time': True, 'publish_robot_description': True, 'mode': 'clip',
        'urdf_file': '/x.urdf', 'stamped': True, 'tuning': 'open'}


def test_parameter_files_put_the_overlays_after_the_config(tmp_path):
    # later params files override earlier ones: a fitted brakes.yaml goes on top of the arm's
    files = []
    for name in ('arm.yaml', 'brakes.yaml', 'stops.yaml'):
        files.append(str(tmp_path / name))
        (tmp_path / name).write_text('rate_governor:\n  ros__parameters: {}\n')
    assert launch_support.parameter_files(files[0]) == files[:1]
    assert launch_support.parameter_files(files[0], f' {files[1]} ,{files[2]},') == files
    with pytest.raises(ValueError, match='params file not found: .*nothing.yaml'):
        launch_support.parameter_files(files[0], str(tmp_path / 'nothing.yaml'))


@pytest.mark.parametrize('namespace, prefix', [('', ''), ('arm', '/arm'), ('/arm/', '/arm')])
def test_replay_arguments_feed_and_record_the_governor(namespace, prefix):
    args = launch_support.replay_arguments('bag', 'out', '2', namespace)
    parsed = build_parser().parse_args(args)
    assert parsed.bag == 'bag' and parsed.rate == 2.0 and parsed.clock
    remaps = parse_remaps(parsed.remap)
    assert remaps['/hand_controller/twist'] == f'{prefix}/rate_governor/cmd_in'
    if prefix:
        assert remaps['/joint_states'] == f'{prefix}/joint_states'
    assert parsed.record == 'out'
    assert parsed.topics == [f'{prefix}/joint_states', f'{prefix}/rate_governor/cmd_in',
                             f'{prefix}/rate_governor/cmd_out',
                             f'{prefix}/rate_governor/max_safe_twist', '/diagnostics',
                             f'{prefix}/rate_governor/safety_config']
    assert build_parser().parse_args(
        launch_support.replay_arguments('bag', '', '1.0')).record is None


def _calls(path):
    with open(path, encoding='utf-8') as stream:
        tree = ast.parse(stream.read(), path)
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                and node.module == 'rms_rate_governor.ros.launch_support' for alias in node.names}
    functions = {node.name for node in ast.walk(tree) if isinstance(node, ast.FunctionDef)}
    return tree, imported, functions


@pytest.mark.parametrize('name', ['rate_governor.launch.py', 'replay.launch.py'])
def test_launch_files_are_thin_and_use_existing_helpers(name):
    tree, imported, functions = _calls(os.path.join(LAUNCH, name))
    assert 'generate_launch_description' in functions
    assert imported, 'the logic lives in launch_support'
    for helper in imported:
        assert callable(getattr(launch_support, helper))
    # every launch argument a LaunchConfiguration reads is declared (here or in the
    # governor launch file that replay.launch.py includes)
    declared, used = set(), set()
    for path in {os.path.join(LAUNCH, name), os.path.join(LAUNCH, 'rate_governor.launch.py')}:
        for node in ast.walk(_calls(path)[0]):
            if isinstance(node, ast.Call) and getattr(node.func, 'id', '') in (
                    'DeclareLaunchArgument', 'LaunchConfiguration', 'SetLaunchConfiguration'):
                key = node.args[0].value
                (declared if node.func.id != 'LaunchConfiguration' else used).add(key)
    assert used <= declared, used - declared
