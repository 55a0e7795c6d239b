"""
What ``~/markers`` shows, as plain geometry in the base frame: the node only makes messages.

The keep-out zones, the payload box at the arm's configuration, the commanded and the maximum
safe twist at the tool (arrows), and the stop envelope: a sphere about the tool origin whose
radius is the predicted braked stop's travel.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
import pinocchio as pin

# a half-space is drawn as a square slab this wide [m] and thick [m] on its boundary plane
HALF_SPACE_SIZE = 40.0
HALF_SPACE_THICKNESS = 0.02
# arrow length per unit of speed: seconds of travel [m per m/s], metres per rad/s
LINEAR_ARROW = 10.0
ANGULAR_ARROW = 100.0
# RGBA
ZONE_COLOUR = (0.9, 0.2, 0.1, 0.35)
PAYLOAD_COLOUR = (0.2, 0.5, 0.9, 0.35)
COMMAND_COLOUR = (0.9, 0.9, 0.1, 1.0)
SAFE_COLOUR = (0.1, 0.9, 0.2, 1.0)
ENVELOPE_COLOUR = (1.0, 0.6, 0.0, 0.25)


@dataclass(frozen=True)
class Shape:
    """
    One drawn shape, base frame.

    :param kind: ``box``, ``arrow`` or ``sphere``
    :param ns: its group (the marker namespace)
    :param name: what it is (a zone's name, ``payload``, ...)
    :param position: box or sphere centre [m]
    :param orientation: quaternion x, y, z, w
    :param size: box edges, sphere diameter thrice, or the arrow's shaft and head widths [m]
    :param points: an arrow's start and end [m]
    :param colour: RGBA
    """

    kind: str
    ns: str
    name: str
    position: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    size: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    points: Tuple[Tuple[float, float, float], ...] = ()
    colour: Tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


def _quaternion(rotation: np.ndarray) -> Tuple[float, float, float, float]:
    coeffs = pin.Quaternion(np.asarray(rotation, dtype=float)).coeffs()
    return tuple(float(c) for c in coeffs)


def _tuple(v) -> Tuple[float, float, float]:
    return tuple(float(x) for x in v)


def _plane_rotation(normal: np.ndarray) -> np.ndarray:
    """Return a rotation whose z axis is ``normal`` (unit)."""
    z = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def zone_shapes(config) -> List[Shape]:
    """Return the keep-out zones of a configuration as boxes (base frame)."""
    out = []
    names = config.zone_names
    boxes = config.keepout_boxes.reshape(-1, 6)
    for k, box in enumerate(boxes):
        out.append(Shape('box', 'keepout', names[k], _tuple(0.5 * (box[:3] + box[3:])),
                         size=_tuple(box[3:] - box[:3]), colour=ZONE_COLOUR))
    for k, plane in enumerate(config.keepout_half_spaces.reshape(-1, 6)):
        rot = _plane_rotation(plane[3:])
        # the slab lies on the keep-out side of the plane
        centre = plane[:3] - 0.5 * HALF_SPACE_THICKNESS * rot[:, 2]
        out.append(Shape('box', 'keepout', names[len(boxes) + k], _tuple(centre),
                         _quaternion(rot), (HALF_SPACE_SIZE, HALF_SPACE_SIZE,
                                            HALF_SPACE_THICKNESS), colour=ZONE_COLOUR))
    return out


def scene(config, tip: np.ndarray, rot_base_tool: np.ndarray, rot_base_command: np.ndarray,
          commanded: Optional[np.ndarray], max_safe: Optional[np.ndarray],
          stop_travel: float) -> List[Shape]:
    """
    Return every shape of ``~/markers``, base frame.

    :param tip: the tool origin [m]
    :param rot_base_tool: the tool frame's rotation in the base frame
    :param rot_base_command: the command frame's rotation in the base frame
    :param commanded: the governed output ``[v; w]``, command frame (None: not drawn)
    :param max_safe: the maximum safe twist along it, command frame (None: not drawn)
    :param stop_travel: the predicted stop's travel, the envelope's radius [m] (nan: none)
    """
    shapes = zone_shapes(config)
    tip = np.asarray(tip, dtype=float)
    if config.payload_box.size:
        centre = tip + rot_base_tool @ config.payload_box[:3]
        shapes.append(Shape('box', 'payload', 'payload', _tuple(centre),
                            _quaternion(rot_base_tool), _tuple(2.0 * config.payload_box[3:]),
                            colour=PAYLOAD_COLOUR))
    for ns, twist, colour in (('commanded', commanded, COMMAND_COLOUR),
                              ('max_safe', max_safe, SAFE_COLOUR)):
        if twist is None:
            continue
        for part, length in ((slice(0, 3), LINEAR_ARROW), (slice(3, 6), ANGULAR_ARROW)):
            end = tip + length * (rot_base_command @ np.asarray(twist, dtype=float)[part])
            shapes.append(Shape('arrow', ns, 'linear' if part.start == 0 else 'angular',
                                size=(0.05, 0.1, 0.1), points=(_tuple(tip), _tuple(end)),
                                colour=colour))
    if np.isfinite(stop_travel) and stop_travel > 0.0:
        shapes.append(Shape('sphere', 'stop_envelope', 'tool', _tuple(tip),
                            size=(2.0 * stop_travel,) * 3, colour=ENVELOPE_COLOUR))
    return shapes


def zone_distances(config, points: np.ndarray) -> np.ndarray:
    """
    Return each keep-out zone's smallest signed distance from ``points`` (base frame) [m].

    In numpy, apart from the compiled one of the stop kernel (the simulator and
    ``rms_bag_report`` use this one): outside a box the distance to it, inside minus the
    distance to its nearest face; a half-space's plane distance along its unit normal,
    positive on the free side.

    :param points: (k, 3) [m]
    """
    out = []
    for box in config.keepout_boxes.reshape(-1, 6):
        excess = np.abs(points - 0.5 * (box[:3] + box[3:])) - 0.5 * (box[3:] - box[:3])
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        inside = np.minimum(np.max(excess, axis=1), 0.0)
        out.append(float(np.min(outside + inside)))
    for plane in config.keepout_half_spaces.reshape(-1, 6):
        normal = plane[3:] / np.linalg.norm(plane[3:])
        out.append(float(np.min((points - plane[:3]) @ normal)))
    return np.array(out)


def box_points(config) -> np.ndarray:
    """Return the tool origin and the payload box's corners, tool frame (k, 3) [m]."""
    points = [np.zeros(3)]
    if config.payload_box.size:
        centre, half = config.payload_box[:3], config.payload_box[3:]
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                for sz in (-1.0, 1.0):
                    points.append(centre + np.array([sx, sy, sz]) * half)
    return np.array(points)
