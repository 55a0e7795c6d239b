"""
Rigid-body mass properties: inertia about a point along an axis, and reduced mass.

Inertia tensors are given as six numbers in URDF order ``[ixx, ixy, ixz, iyy, iyz, izz]``, about
the body's centre of mass and in the axes of the frame its centre of mass is given in.

Layer: core (numpy, numba, pinocchio; no ROS).
"""

from dataclasses import dataclass
from typing import Sequence

import numpy as np


class MassPropertiesError(ValueError):
    """Mass properties that no rigid body can have."""


def inertia_matrix(six: Sequence[float]) -> np.ndarray:
    """
    Return the symmetric 3 x 3 tensor of ``[ixx, ixy, ixz, iyy, iyz, izz]`` [kg m^2].

    :param six: the six independent components, URDF order
    """
    ixx, ixy, ixz, iyy, iyz, izz = (float(x) for x in six)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True)
class MassProperties:
    """
    One rigid body.

    :param mass: [kg]
    :param com: centre of mass in the reference frame [m]
    :param inertia: 3 x 3 inertia about the centre of mass, reference-frame axes [kg m^2]
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @classmethod
    def from_parameters(cls, name: str, mass: float, com: Sequence[float],
                        inertia6: Sequence[float]) -> 'MassProperties':
        """
        Validate and build mass properties from parameter values.

        :param name: the body's name, for error messages
        :param mass: [kg], > 0
        :param com: three coordinates [m]
        :param inertia6: ``[ixx, ixy, ixz, iyy, iyz, izz]`` about the CoM [kg m^2]
        :raises MassPropertiesError: when no rigid body has these properties
        """
        if not np.isfinite(mass) or mass <= 0.0:
            raise MassPropertiesError(f'{name}: mass must be > 0 kg, got {mass}')
        com_arr = np.asarray(com, dtype=float)
        if com_arr.shape != (3,) or not np.all(np.isfinite(com_arr)):
            raise MassPropertiesError(f'{name}: com must be 3 finite numbers, got {list(com)}')
        if len(inertia6) != 6:
            raise MassPropertiesError(
                f'{name}: inertia needs 6 values [ixx, ixy, ixz, iyy, iyz, izz], '
                f'got {len(inertia6)}')
        tensor = inertia_matrix(inertia6)
        if not np.all(np.isfinite(tensor)):
            raise MassPropertiesError(f'{name}: inertia has non-finite values')
        principal = np.linalg.eigvalsh(tensor)
        scale = max(float(np.max(np.abs(principal))), 1e-12)
        if principal[0] < -1e-9 * scale:
            raise MassPropertiesError(
                f'{name}: inertia is not positive semi-definite (principal moments {principal})')
        a, b, c = principal
        if a + b < c * (1.0 - 1e-9) - 1e-12:
            raise MassPropertiesError(
                f'{name}: principal moments {principal} break the triangle inequality')
        return cls(mass=float(mass), com=com_arr, inertia=tensor)

    def inertia_about(self, point: np.ndarray, axis: np.ndarray) -> float:
        """
        Return the moment of inertia about the line through ``point`` along ``axis`` [kg m^2].

        ``I = a^T (I_c + m (|r|^2 E - r r^T)) a`` with ``r = com - point`` (parallel axis).

        :param point: a point of the axis, reference frame [m]
        :param axis: a unit vector, reference-frame axes
        """
        r = self.com - np.asarray(point, dtype=float)
        a = np.asarray(axis, dtype=float)
        ra = float(r @ a)
        return float(a @ self.inertia @ a) + self.mass * (float(r @ r) - ra * ra)


def reduced(a: float, b: float) -> float:
    """Return ``a b / (a + b)``, the reduced mass or inertia of two bodies [kg or kg m^2]."""
    return a * b / (a + b)
