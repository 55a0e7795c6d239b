"""ament_flake8 and ament_pep257 over the package, its tests and its launch files."""

import os

from ament_flake8.main import main_with_errors
from ament_pep257.main import main as pep257_main
from helpers import REPO


PATHS = [os.path.join(REPO, p) for p in ('rms_rate_governor', 'test', 'launch', 'bench',
                                         'setup.py')]


def test_flake8():
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


def test_pep257():
    rc = pep257_main(argv=[p for p in PATHS if not p.endswith('setup.py')])
    assert rc == 0, 'pep257 errors (printed above)'
