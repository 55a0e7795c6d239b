"""The safety checksum: stable for a configuration, changed by every covered parameter."""

import json
import os
import re
import subprocess
import sys

from helpers import changed_value, checksum_by_hand, REPO
import pytest
from rms_rate_governor.core.governor import urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters, PARAMETERS
from rms_rate_governor.core.safety import COVERED, NOT_COVERED, safety_checksum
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
