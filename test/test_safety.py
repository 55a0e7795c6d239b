"""The safety checksum: stable for a configuration, changed by every covered parameter."""

import json
import os
import re
import subprocess
import sys

from helpers import changed_value, checksum_by_hand, REPO
import pytest
import rclpy
from rclpy.parameter import Parameter
from rms_rate_governor.core.governor import urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters, PARAMETERS, \
    params_yaml
from rms_rate_governor.core.safety import COVERED, NOT_COVERED, safety_checksum, safety_yaml
from rms_rate_governor.tools.rate_limit import main as rate_limit_main

CONFIG = os.path.join(REPO, 'config', 'srms_32k.yaml')


def test_the_checksum_is_the_params_files_and_the_same_in_another_process(capsys):
    cfg = build_config(load_yaml_parameters(CONFIG))
    here = safety_checksum(cfg, urdf_text(cfg))
    assert len(here) == 8 and here == checksum_by_hand(CONFIG)
    code = ('from rms_rate_governor.core.governor import urdf_text\n'
            'from rms_rate_governor.core.params import build_config, load_yaml_parameters\n'
            'from rms_rate_governor.core.safety import safety_checksum\n'
            f'cfg = build_config(load_yaml_parameters({CONFIG!r}))\n'
            'print(safety_checksum(cfg, urdf_text(cfg)))\n')
    other = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True,
                           text=True, timeout=300, check=True)
    assert other.stdout.strip() == here
    # rms_rate_limit --json prints it for the params file
    assert rate_limit_main(['--config', CONFIG, '--joints', '-90', '90', '-71', '0', '0', '0',
                            '--degrees', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['safety_checksum'] == here


@pytest.mark.parametrize('name', COVERED)
def test_every_covered_parameter_changes_the_checksum(name):
    # from a configuration where the parameter can change alone, only it is changed
    values = load_yaml_parameters(CONFIG)
    if name == 'joint_damping':
        values.update(joint_stiffness=[1e5], joint_rotor_inertia=[10.0])
    if name in ('estimator', 'keepout_half_spaces', 'keepout_names'):
        values.update(keepout_boxes=[], keepout_names=[], stop_time=0.0)
    if name == 'keepout_names':
        values.update(keepout_half_spaces=[0.0, 0.0, 40.0, 0.0, 0.0, -1.0],
                      keepout_names=['ceiling'])
    if name == 'keepout_half_spaces':
        values.update(keepout_half_spaces=[0.0, 0.0, 40.0, 0.0, 0.0, -1.0])
    cfg = build_config(values)
    before = safety_checksum(cfg, urdf_text(cfg))
    values[name] = changed_value(name, cfg.as_dict()[name])
    if name == 'keepout_names':
        values[name] = ['roof']
    altered = build_config(values)
    assert safety_checksum(altered, urdf_text(altered)) != before, name
    # and the URDF's content
    assert safety_checksum(cfg, urdf_text(cfg) + ' ') != before


def test_the_uncovered_ones_are_the_documented_few():
    assert set(NOT_COVERED) | set(COVERED) == {s.name for s in PARAMETERS}
    values = load_yaml_parameters(CONFIG)
    cfg = build_config(values)
    before = safety_checksum(cfg, urdf_text(cfg))
    values.update(stamped=True, diagnostic_period=2.0, publish_robot_description=True,
                  tuning='open', expected_safety_checksum='0123abcd')
    other = build_config(values)
    assert safety_checksum(other, urdf_text(other)) == before


def test_the_documented_checksums_of_the_bundled_configs():
    with open(os.path.join(REPO, 'docs', 'security.md'), encoding='utf-8') as stream:
        rows = re.findall(r'^\| `(config/[a-z0-9_]+\.yaml)` \| ([0-9a-f]{8}) \|$', stream.read(),
                          re.MULTILINE)
    bundled = sorted(f'config/{name}' for name in os.listdir(os.path.join(REPO, 'config')))
    assert sorted(path for path, _ in rows) == bundled
    for path, documented in rows:
        cfg = build_config(load_yaml_parameters(os.path.join(REPO, path)))
        assert safety_checksum(cfg, urdf_text(cfg)) == documented, path
    # and the first, independently of the package's serialisation
    assert dict(rows)['config/srms_32k.yaml'] == checksum_by_hand(CONFIG)


def rcl_values(path):
    """Return the parameters rcl's own parser gives a node ``rate_governor`` from ``path``."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(path)])
    try:
        node = rclpy.create_node('rate_governor', context=ctx,
                                 automatically_declare_parameters_from_overrides=True)
        try:
            return {name: (p.type_, p.value) for name, p in node._parameters.items()}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_strings_that_look_like_numbers_stay_strings_for_rcl(tmp_path):
    # rcl types a plain scalar by what it parses as: these would be a double, an integer, a
    # bool and a double
    values = {'expected_safety_checksum': '33998e75', 'locked_joint': '01234589',
              'keepout_names': ['n', '1e5'], 'stop_distance': 1e-6, 'brake_torques': [805.0],
              'single_source': True}
    path = tmp_path / 'p.yaml'
    path.write_text(params_yaml('/rate_governor', values))
    got = rcl_values(path)
    T = Parameter.Type
    assert got['expected_safety_checksum'] == (T.STRING, '33998e75')
    assert got['locked_joint'] == (T.STRING, '01234589')
    assert got['keepout_names'] == (T.STRING_ARRAY, ['n', '1e5'])
    assert got['stop_distance'] == (T.DOUBLE, 1e-6)
    assert got['brake_torques'] == (T.DOUBLE_ARRAY, [805.0])
    assert got['single_source'] == (T.BOOL, True)
    # and this package's reader types them as rcl does
    assert load_yaml_parameters(str(path)) == values


@pytest.mark.parametrize('name', ['srms_32k_berthing.yaml', 'ssrms_20t_berthing.yaml'])
def test_the_safety_config_read_by_rcl_is_the_configuration(tmp_path, name):
    cfg = build_config(load_yaml_parameters(os.path.join(REPO, 'config', name)))
    path = tmp_path / 'safety_config.yaml'
    path.write_text(safety_yaml(cfg, urdf_text(cfg)))
    got = rcl_values(path)
    kinds = {s.name: s.kind for s in PARAMETERS}
    types = {'double': Parameter.Type.DOUBLE, 'double_array': Parameter.Type.DOUBLE_ARRAY,
             'string': Parameter.Type.STRING, 'string_array': Parameter.Type.STRING_ARRAY,
             'bool': Parameter.Type.BOOL}
    assert all(got[n][0] == types[kinds[n]] for n in got if n in kinds), got
    again = build_config({n: v for n, (_, v) in got.items() if n in kinds})
    checksum = safety_checksum(cfg, urdf_text(cfg))
    assert safety_checksum(again, urdf_text(again)) == checksum
    assert got['expected_safety_checksum'][1] == checksum


def test_a_params_file_is_read_as_rcl_merges_it(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    use_sim_time: true\n    stop_distance: 1.0\n'
                    '    stop_angle: 0.1\n'
                    'rate_governor:\n  ros__parameters:\n    stop_distance: 2.5e-1\n'
                    '    qos_overrides:\n      /rate_governor/cmd_in:\n        subscription:\n'
                    '          depth: 5\n')
    assert load_yaml_parameters(str(path)) == {'stop_distance': 0.25, 'stop_angle': 0.1}
