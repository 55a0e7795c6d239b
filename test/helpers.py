"""Test helpers: the bundled SRMS governor, inline URDFs and a ROS probe node."""

import hashlib
import json
import math
import os
import subprocess
import time

import numpy as np

# the installed executable next to this Python, or on PATH
from rms_rate_governor.core.governor import build_governor
from rms_rate_governor.core.params import build_config, load_yaml_parameters, PARAMETERS, \
    without_zones
from rms_rate_governor.tools.demo import executable as venv_executable  # noqa: F401
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG_32K = os.path.join(REPO, 'config', 'srms_32k.yaml')
SRMS_JOINTS = ['shoulder_yaw', 'shoulder_pitch', 'elbow_pitch', 'wrist_pitch', 'wrist_yaw',
               'wrist_roll']
CONFIG_1 = np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0])
CONFIG_2 = np.radians([-48.0, 118.0, -118.0, -26.0, -39.0, 3.0])


def srms_governor(path=CONFIG_32K, **overrides):
    """Return a core governor for a bundled config file, with parameter overrides."""
    values = load_yaml_parameters(path)
    values.update(overrides)
    if values.get('estimator') == 'paper':
        values = without_zones(values)
    return build_governor(build_config(values))


def random_reachable(arm, rng, margin=0.15, min_sigma=0.05):
    """Return a configuration inside the limits and away from singularities."""
    lower = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    upper = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    while True:
        q = rng.uniform(lower + margin, upper - margin)
        sigma = np.linalg.svd(arm.state(q).jacobian, compute_uv=False)
        if sigma[-1] > min_sigma:
            return q


def chain_urdf(joints, tool_xyz='0.3 0 0'):
    """
    Return the URDF of a serial chain: one link per joint, then a tool link.

    :param joints: list of (type, axis xyz, origin xyz) per joint
    :param tool_xyz: the tool frame's origin in the last link
    """
    parts = ['<robot name="chain"><link name="base"/>']
    parent = 'base'
    for k, (kind, axis, origin) in enumerate(joints):
        child = f'link{k}'
        limit = '' if kind == 'continuous' else \
            '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
        parts.append(
            f'<joint name="j{k}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{origin}" rpy="0 0 0"/><axis xyz="{axis}"/>{limit}</joint>'
            f'<link name="{child}"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" '
            f'ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>')
        parent = child
    parts.append(f'<joint name="tool_joint" type="fixed"><parent link="{parent}"/>'
                 f'<child link="tool"/><origin xyz="{tool_xyz}" rpy="0 0 0"/></joint>'
                 '<link name="tool"/></robot>')
    return ''.join(parts)


def start_process(argv, env=None):
    """Start a process whose output goes to a temporary log; return (process, log path)."""
    log = os.path.join(os.environ.get('TMPDIR', '/tmp'),
                       f'rms_test_{os.getpid()}_{time.monotonic_ns()}.log')
    stream = open(log, 'w')
    proc = subprocess.Popen(argv, stdout=stream, stderr=subprocess.STDOUT, env=env)
    stream.close()
    return proc, log


def stop_process(proc, timeout=10.0):
    """
    Interrupt a process (SIGINT, as Ctrl-C) and return its exit code.

    One that has not ended ``timeout`` after the signal is killed (exit code -9), after its
    threads' stacks (``py-spy dump``) are printed for the failing test's report: a governor once
    hung there, and the stack is what tells why.
    """
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            try:
                dump = subprocess.run([venv_executable('py-spy'), 'dump', '--pid', str(proc.pid)],
                                      capture_output=True, text=True, timeout=30, check=False)
                print(f'pid {proc.pid} still running {timeout:g} s after SIGINT:\n'
                      f'{dump.stdout}{dump.stderr}')
            except (OSError, subprocess.TimeoutExpired) as err:
                print(f'pid {proc.pid} still running {timeout:g} s after SIGINT; py-spy: {err}')
            proc.kill()
            proc.wait()
    return proc.returncode


def checksum_by_hand(path, urdf_path=None):
    """Return the digest from the params file alone, serialised here (not by the package)."""
    with open(path, encoding='utf-8') as stream:
        given = yaml.safe_load(stream)['rate_governor']['ros__parameters']
    values = {spec.name: spec.default for spec in PARAMETERS}
    values.update(given)
    kinds = {spec.name: spec.kind for spec in PARAMETERS}
    skipped = {'stamped', 'publish_robot_description', 'diagnostic_period', 'urdf_file',
               'robot_description', 'tuning', 'expected_safety_checksum'}
    lines = []
    for name in sorted(kinds):
        if name in skipped:
            continue
        kind, value = kinds[name], values[name]
        if kind == 'double':
            text = '%.17g' % float(value)
        elif kind == 'double_array':
            text = '[' + ','.join('%.17g' % float(v) for v in value) + ']'
        elif kind == 'bool':
            text = 'true' if value else 'false'
        elif kind == 'string':
            text = json.dumps(value)
        else:
            text = json.dumps(list(value))
        lines.append(f'{name}\t{kind}\t{text}')
    with open(urdf_path or os.path.join(REPO, 'urdf', 'srms.urdf'), 'rb') as stream:
        lines.append('urdf\tsha256\t' + hashlib.sha256(stream.read()).hexdigest())
    return hashlib.sha256(('\n'.join(lines) + '\n').encode()).hexdigest()[:8]


def changed_value(name, value):
    """Return a different valid value of a parameter of the 32K config."""
    spec = next(s for s in PARAMETERS if s.name == name)
    if spec.kind == 'bool':
        return not value
    if spec.kind == 'string':
        if spec.choices:
            return next(c for c in spec.choices if c != value)
        return {'locked_joint': 'elbow_pitch'}.get(name, value + '_other')
    if spec.kind == 'string_array':
        return list(value) + ['extra'] if name == 'keepout_names' else list(value[::-1])
    if spec.kind == 'double':
        bumped = value * 1.001 if value else 0.001
        return bumped if spec.upper is None or bumped <= spec.upper else value * 0.999
    arr = np.array(value, dtype=float).ravel()
    if arr.size == 0:
        return [1.0, 2.0, 3.0, 2.0, 3.0, 4.0]
    if name == 'keepout_boxes':
        return (arr + 0.01).tolist()
    bumped = arr * 1.001 + (0.001 if not np.any(arr) else 0.0)
    return bumped.tolist()
