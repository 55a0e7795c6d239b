"""Shared fixtures: an isolated DDS domain per test session, the repository paths."""

import os
import random
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Every test session gets a domain of its own and discovery on this machine only, so parallel
# runs and other ROS processes here do not cross-talk.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))


def _python_kernels():
    """
    Run every kernel of ``kernels.py`` as Python; ``stop_kernel.py`` stays compiled.

    The mutation run (``bench/mutation.py``) sets ``RMS_PYTHON_KERNELS=1``: each mutant of
    kernels.py would otherwise be compiled again (a minute or more), and ``NUMBA_DISABLE_JIT``
    would leave ``braked_stop``'s integration in Python too (seconds per command). Each
    dispatcher is replaced by its Python function, in kernels.py and wherever it was imported
    by name; a record argument is passed as a ``np.recarray``, whose fields Python reads as
    attributes as numba does. Python differs from the compiled code at the edges only (a
    square root of a negative raises instead of giving nan; the governor turns either into a
    zero). stop_kernel.py's compiled functions keep the ``svd_jacobi`` they were compiled with.
    ``svd_jacobi``, which the mutation run does not mutate and which in Python would take a
    third of each run, is numpy's SVD here, padded to its shapes (``test_kernels.py`` holds
    the two equal to 1e-9 in the ordinary suite).
    """
    from rms_rate_governor.core import governor, kernels, stop_kernel  # noqa: F401

    def as_python(function):
        def call(*args, **kwargs):
            return function(*(a.view(np.recarray) if isinstance(a, np.ndarray) and a.dtype.names
                              else a for a in args), **kwargs)
        call.__name__ = call.__qualname__ = function.__name__
        call.py_func = function
        return call

    def svd_by_numpy(a):
        m, n = a.shape
        u, s, vt = np.linalg.svd(a, full_matrices=False)
        k = s.size
        u_n, s_n, v_n = np.zeros((m, n)), np.zeros(n), np.zeros((n, n))
        u_n[:, :k], s_n[:k], v_n[:, :k] = u, s, vt.T
        return u_n, s_n, v_n

    swapped = {}
    for key, value in list(vars(kernels).items()):
        if hasattr(value, 'py_func') and hasattr(value, 'overloads'):
            swapped[id(value)] = (value, as_python(
                svd_by_numpy if key == 'svd_jacobi' else value.py_func))
            setattr(kernels, key, swapped[id(value)][1])
    for module in list(sys.modules.values()):
        name = getattr(module, '__name__', '')
        # stop_kernel's compiled functions call svd_jacobi as they were compiled
        if name.startswith('rms_rate_governor.') and name != stop_kernel.__name__:
            for key, value in list(vars(module).items()):
                if id(value) in swapped and swapped[id(value)][0] is value:
                    setattr(module, key, swapped[id(value)][1])


if os.environ.get('RMS_PYTHON_KERNELS') == '1':
    _python_kernels()


@pytest.fixture(scope='session')
def repo():
    """Return the repository root."""
    return REPO
