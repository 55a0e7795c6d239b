"""
A scripted hand-controller session: sweeps on every axis, full deflections, combined commands.

:func:`deflection` gives the stick deflection (translation x, y, z; rotation roll, pitch, yaw,
each in [-1, 1]) at a time; :data:`SEGMENTS` is the script. Used by the demo and by the bag
generator.

Layer: bags (rosbag2 tools; uses the core).
"""

from dataclasses import dataclass
import math
from typing import Tuple

import numpy as np

AXIS_NAMES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')


@dataclass(frozen=True)
class Segment:
    """
    One piece of the script.

    :param name: what the operator does
    :param duration: [s]
    :param axes: deflection direction (6 numbers; scaled by the profile)
    :param profile: ``ramp`` (0 -> 1 -> 0 triangle), ``hold`` (full, with 0.3 s edges),
        ``release`` (zero)
    """

    name: str
    duration: float
    axes: Tuple[float, ...]
    profile: str


def _axis(k: int, sign: float = 1.0) -> Tuple[float, ...]:
    out = [0.0] * 6
    out[k] = sign
    return tuple(out)


SEGMENTS: Tuple[Segment, ...] = tuple(
    [Segment(f'sweep {AXIS_NAMES[k]}', 4.5, _axis(k), 'ramp') for k in range(6)] +
    [Segment('release', 1.0, (0.0,) * 6, 'release')] +
    [Segment(f'full {AXIS_NAMES[k]}', 3.0, _axis(k, -1.0 if k % 2 else 1.0), 'hold')
     for k in range(6)] +
    [Segment('release', 1.0, (0.0,) * 6, 'release'),
     Segment('combined x + yaw', 4.0, (0.7, 0.0, 0.0, 0.0, 0.0, 0.7), 'ramp'),
     Segment('combined y, z + pitch', 4.0, (0.0, 0.6, -0.6, 0.0, 0.6, 0.0), 'ramp'),
     Segment('full z + roll', 3.0, (0.0, 0.0, 1.0, 1.0, 0.0, 0.0), 'hold'),
     Segment('release', 3.0, (0.0,) * 6, 'release')])


def duration() -> float:
    """Return the script's length [s]."""
    return sum(s.duration for s in SEGMENTS)


def segment_at(t: float) -> Tuple[int, float]:
    """Return the index of the segment running at ``t`` and the time into it [s]."""
    start = 0.0
    for k, seg in enumerate(SEGMENTS):
        if t < start + seg.duration:
            return k, t - start
        start += seg.duration
    return len(SEGMENTS) - 1, SEGMENTS[-1].duration


def deflection(t: float) -> np.ndarray:
    """Return the six stick deflections at time ``t`` [s] of the script."""
    k, tau = segment_at(t)
    seg = SEGMENTS[k]
    if seg.profile == 'release' or t >= duration():
        gain = 0.0
    elif seg.profile == 'ramp':
        gain = 1.0 - abs(2.0 * tau / seg.duration - 1.0)
    else:
        edge = 0.3
        gain = min(1.0, tau / edge, (seg.duration - tau) / edge)
    return np.asarray(seg.axes) * max(0.0, gain)


def wobble(t: float, seed: int, amplitude: float = 0.02) -> np.ndarray:
    """Return a small, seeded, smooth hand tremor added on top of the script."""
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0.0, 2.0 * math.pi, 6)
    freqs = rng.uniform(0.3, 1.5, 6)
    return amplitude * np.sin(2.0 * math.pi * freqs * t + phases)
