"""The layers' contract (``.importlinter``) holds, and it catches a violation."""

import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# next to the interpreter in .venv/; on the PATH elsewhere (colcon: pip install import-linter)
LINT = shutil.which('lint-imports', path=os.path.dirname(sys.executable)) or \
    shutil.which('lint-imports')
pytestmark = pytest.mark.skipif(LINT is None, reason='lint-imports (import-linter) not installed')


def lint(root):
    """Run lint-imports on the package below ``root``; return (exit code, output)."""
    env = dict(os.environ, PYTHONPATH=root)
    done = subprocess.run([LINT, '--config', os.path.join(root, '.importlinter'),
                           '--no-cache'], cwd=root, env=env, capture_output=True, text=True,
                          timeout=120)
    return done.returncode, done.stdout + done.stderr


def test_the_tree_keeps_every_contract():
    code, out = lint(REPO)
    assert code == 0, out
    assert 'Contracts: 3 kept, 0 broken.' in out, out


@pytest.mark.parametrize('module, line, contract', [
    ('core/mass.py', 'import rclpy', 'rms_rate_governor.core is not allowed to import rclpy'),
    ('core/model.py', 'from ..sim import brake_sim',
     'rms_rate_governor.core is not allowed to import rms_rate_governor.sim'),
    ('bags/report.py', 'from ..sim import campaign',
     'rms_rate_governor.bags is not allowed to import rms_rate_governor.sim'),
    ('sim/campaign.py', 'import rclpy',
     'rms_rate_governor.sim is not allowed to import rclpy'),
])
def test_a_violation_breaks_the_contract(tmp_path, module, line, contract):
    shutil.copytree(os.path.join(REPO, 'rms_rate_governor'), tmp_path / 'rms_rate_governor',
                    ignore=shutil.ignore_patterns('__pycache__'))
    shutil.copy(os.path.join(REPO, '.importlinter'), tmp_path / '.importlinter')
    with open(tmp_path / 'rms_rate_governor' / module, 'a', encoding='utf-8') as stream:
        stream.write(f'\n{line}  # noqa\n')
    code, out = lint(str(tmp_path))
    assert code != 0, out
    assert contract in out, out
