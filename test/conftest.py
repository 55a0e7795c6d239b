"""Shared fixtures: an isolated DDS domain per test session, the repository paths."""

import os
import random

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Every test session gets a domain of its own and discovery on this machine only, so parallel
# runs and other ROS processes here do not cross-talk.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 100))


@pytest.fixture(scope='session')
def repo():
    """Return the repository root."""
    return REPO
