"""
The logic of the launch files, as plain functions that the tests run without ``launch``.

The launch files in ``launch/`` only turn launch arguments into these calls' inputs.

Layer: ros (the node shell; uses the core).
"""

import os
from typing import Dict, List

# The bundled bags' hand-controller topic.
HAND_CONTROLLER_TOPIC = '/hand_controller/twist'


def _ns(namespace: str) -> str:
    return '/' + namespace.strip('/') if namespace.strip('/') else ''


def _true(text: str) -> bool:
    return text.strip().lower() in ('true', '1', 'yes')


def governor_overrides(mode: str, use_sim_time: str, urdf: str, stamped: str = '',
                       tuning: str = '') -> Dict[str, object]:
    """
    Return the parameter overrides the launch arguments give the governor.

    :param mode: '' (keep the config file's) or a mode name
    :param use_sim_time: 'true' or 'false' (any case), or '1' / '0'
    :param urdf: '' (the bundled URDF) or a path
    :param stamped: '' (keep the config file's), or 'true' / 'false'
    :param tuning: '' (keep the config file's, or the default: locked), 'locked' or 'open'
    """
    overrides: Dict[str, object] = {
        'use_sim_time': _true(use_sim_time),
        'publish_robot_description': True,
    }
    if stamped:
        overrides['stamped'] = _true(stamped)
    if mode:
        overrides['mode'] = mode
    if urdf:
        overrides['urdf_file'] = urdf
    if tuning:
        overrides['tuning'] = tuning
    return overrides


def parameter_files(config: str, overlay: str = '') -> List[str]:
    """
    Return the governor's params files in the order they apply: ``config``, then the overlays.

    A later file overrides what an earlier one sets (ROS's own rule for several
    ``--params-file``), so a fitted ``brakes.yaml`` goes on top of the arm's config.

    :param config: the arm's params file
    :param overlay: '' or params files separated by commas (spaces around them are ignored)
    :raises ValueError: when a file named is not there
    """
    files = [config] + [f.strip() for f in overlay.split(',') if f.strip()]
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        raise ValueError(f'params file not found: {", ".join(missing)}')
    return files


def governor_topics(namespace: str = '') -> Dict[str, str]:
    """Return the governor's topic names under ``namespace``."""
    ns = _ns(namespace)
    return {'cmd_in': f'{ns}/rate_governor/cmd_in', 'cmd_out': f'{ns}/rate_governor/cmd_out',
            'max_safe_twist': f'{ns}/rate_governor/max_safe_twist',
            'safety_config': f'{ns}/rate_governor/safety_config',
            'joint_states': f'{ns}/joint_states', 'diagnostics': '/diagnostics'}


def replay_arguments(bag: str, output: str, rate: str, namespace: str = '',
                     command_topic: str = HAND_CONTROLLER_TOPIC) -> List[str]:
    """
    Return the ``rms_bag_replay`` command line that feeds the governor and records it.

    :param bag: the bag to play
    :param output: the bag to record ('' for none)
    :param rate: playback rate factor
    :param namespace: the governor's namespace
    :param command_topic: the bag's hand-controller topic
    """
    topics = governor_topics(namespace)
    args = [bag, '--rate', str(float(rate)), '--clock',
            '--remap', f'{command_topic}:={topics["cmd_in"]}']
    if topics['joint_states'] != '/joint_states':
        args += ['--remap', f'/joint_states:={topics["joint_states"]}']
    if output:
        args += ['--record', output, '--topics', topics['joint_states'], topics['cmd_in'],
                 topics['cmd_out'], topics['max_safe_twist'], topics['diagnostics'],
                 topics['safety_config']]
    return args
