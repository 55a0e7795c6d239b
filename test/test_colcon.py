"""
The colcon route: ``colcon build`` in a temporary workspace, then the installed executables.

colcon, ament_package and the setup scripts come from PyPI here (``colcon-common-extensions``,
``ros-jazzy-ament-package``); on a full ROS 2 install they are the same tools.
"""

import os
import pathlib
import shutil
import subprocess
import sys

from helpers import CONFIG_1, REPO, srms_governor, start_process, stop_process
import numpy as np
from probe import Probe
import pytest
import rclpy


PACKAGE_ENTRIES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'rms_rate_governor',
                   'config', 'urdf', 'launch')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp('colcon_ws')
    src = ws / 'src' / 'rms_rate_governor'
    src.mkdir(parents=True)
    for entry in PACKAGE_ENTRIES:
        path = os.path.join(REPO, entry)
        if os.path.isdir(path):
            shutil.copytree(path, src / entry,
                            ignore=shutil.ignore_patterns('__pycache__', '*.pyc'))
        else:
            shutil.copy(path, src / entry)
    env = dict(os.environ)
    env['PATH'] = os.path.dirname(sys.executable) + os.pathsep + env.get('PATH', '')
    colcon = [sys.executable, '-m', 'colcon']
    listed = subprocess.run(colcon + ['list'], cwd=ws, env=env, capture_output=True,
                            text=True, timeout=120, check=True)
    built = subprocess.run(colcon + ['build', '--event-handlers', 'console_direct-'],
                           cwd=ws, env=env, capture_output=True, text=True, timeout=600,
                           check=False)
    assert built.returncode == 0, built.stdout + built.stderr
    share_compiled_kernels(ws)
    return ws, env, listed.stdout


def share_compiled_kernels(ws):
    """
    Copy the source tree's compiled kernels (numba's cache) next to the install's copies.

    numba keeps each kernel's machine code beside its source file and takes it only while that
    file has the modification time and size it was compiled from; colcon copies the sources
    with their times, so the install's warm-up (below) loads what ``make venv`` compiled instead
    of compiling all of it again (about 100 s). If the stamps differ it compiles, as before.
    """
    tree = os.path.join(REPO, 'rms_rate_governor')
    installed = next((ws / 'install').rglob('rms_rate_governor/core/kernels.py')).parent.parent
    for cache in pathlib.Path(tree).rglob('__pycache__'):
        target = installed / cache.relative_to(tree)
        for compiled in list(cache.glob('*.nbi')) + list(cache.glob('*.nbc')):
            target.mkdir(exist_ok=True)
            shutil.copy2(compiled, target / compiled.name)


def sourced(ws, command):
    return ['bash', '-c', f'source {ws}/install/setup.bash && exec {command}']


def test_colcon_identifies_an_ament_python_package(workspace):
    ws, env, listed = workspace
    assert 'rms_rate_governor' in listed and '(ros.ament_python)' in listed
    share = ws / 'install' / 'rms_rate_governor' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'rms_rate_governor').exists()
    for rel in ('urdf/srms.urdf', 'config/srms_32k.yaml', 'package.xml'):
        assert (share / 'rms_rate_governor' / rel).exists(), rel
    lib = ws / 'install' / 'rms_rate_governor' / 'lib' / 'rms_rate_governor'
    assert (lib / 'rate_governor').exists() and (lib / 'rms_rate_limit').exists()


def test_installed_table_tool_finds_its_data_through_the_ament_index(workspace):
    ws, env, _ = workspace
    tool = ws / 'install' / 'rms_rate_governor' / 'lib' / 'rms_rate_governor' / 'rms_rate_limit'
    # the data lookup is the subject: the paper's estimator, whose kernels compile in seconds
    # (braked_stop's first call in a fresh install compiles its own for about 40 s)
    out = subprocess.run(sourced(ws, f'{tool} --joints -90 90 -71 0 0 0 --degrees --json '
                                     '--estimator paper'),
                         env=env, capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    assert '"governed_translation_m_s"' in out.stdout


def test_installed_rate_governor_governs(workspace):
    ws, env, _ = workspace
    node = ws / 'install' / 'rms_rate_governor' / 'lib' / 'rms_rate_governor' / 'rate_governor'
    config = ws / 'install' / 'rms_rate_governor' / 'share' / 'rms_rate_governor' / 'config' / \
        'srms_32k.yaml'
    # A fresh colcon install has no compiled kernels, and the node compiles them before it
    # subscribes: 40 s on an idle 2-core VM, over 300 s beside two campaigns, so no deadline on
    # the connection could tell a slow compile from a node that never subscribes. They are
    # warmed first in the install, as `make venv` does for the venv (its own process, run to
    # completion; it loads the tree's, share_compiled_kernels), and the wait is then for
    # discovery alone.
    warm = subprocess.run(sourced(ws, f'{sys.executable} -m rms_rate_governor.core.warm'),
                          cwd=ws, env=env, capture_output=True, text=True, timeout=3600,
                          check=False)
    assert warm.returncode == 0, warm.stdout + warm.stderr
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    proc, log = start_process(sourced(ws, f'{node} --ros-args --params-file {config}'), env=env)
    probe = Probe(ctx)
    try:
        assert probe.wait_connected(60.0), open(log).read()
        probe.q = list(CONFIG_1)
        assert probe.wait_governing(), open(log).read()
        out = probe.command_and_wait([0.99, 0, 0, 0, 0, 0])
        expected = srms_governor().step(CONFIG_1, [0.99, 0, 0, 0, 0, 0]).twist
        np.testing.assert_allclose(out, expected, rtol=1e-9)
    finally:
        probe.destroy()
        code = stop_process(proc)
        rclpy.try_shutdown(context=ctx)
    assert code == 0, open(log).read()
