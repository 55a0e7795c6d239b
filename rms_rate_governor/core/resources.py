"""
Where the package's data files (URDF, config, bags) are, however it was installed.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

import os
import sys

PACKAGE = 'rms_rate_governor'


def share_dir() -> str:
    """
    Return the package's share directory.

    In order: the ament index (colcon install or a sourced ROS workspace), the Python prefix's
    ``share/`` (``pip install .``), the source tree (``pip install -e .`` or a checkout).
    """
    try:
        from ament_index_python.packages import get_package_share_directory, \
            PackageNotFoundError
        try:
            return get_package_share_directory(PACKAGE)
        except (PackageNotFoundError, ValueError, KeyError, OSError):
            pass
    except ImportError:
        pass
    prefix_share = os.path.join(sys.prefix, 'share', PACKAGE)
    if os.path.isdir(os.path.join(prefix_share, 'urdf')):
        return prefix_share
    # the source tree: rms_rate_governor/core/ is two levels below it
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def data_path(*parts: str) -> str:
    """Return the path of a data file below the share directory, e.g. ``('urdf', 'srms.urdf')``."""
    return os.path.join(share_dir(), *parts)
