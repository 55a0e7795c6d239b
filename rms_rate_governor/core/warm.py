"""
Compile the numba kernels ahead of use: ``python -m rms_rate_governor.core.warm``.

The kernels are compiled on first call (all of them in 71 s on this project's 2-core VM on
2026-12-18, as this module printed it) and cached next to the installed package, or in numba's
user cache when that is read-only. The Makefile runs this after every install so that no node
pays the compile time. A node with a cold cache compiles them before it subscribes (it then
starts that much later); either way its first command is governed at full speed.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

import sys
import time

from .governor import build_governor
from .params import build_config, load_yaml_parameters, without_zones
from .resources import data_path


def main() -> int:
    """Warm one governor of each estimator and mode."""
    start = time.perf_counter()
    for estimator in ('paper', 'braked_stop'):
        for mode in ('full_deflection', 'proportional', 'clip'):
            values = load_yaml_parameters(data_path('config', 'srms_32k.yaml'))
            values.update(estimator=estimator, mode=mode)
            if estimator == 'paper':
                values = without_zones(values)
            build_governor(build_config(values)).warm()
    print(f'rms_rate_governor: kernels compiled and cached in '
          f'{time.perf_counter() - start:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
