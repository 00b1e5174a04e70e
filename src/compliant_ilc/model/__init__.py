"""Arm models: parameters, reference dynamics, compiled kernels and elastic laws."""

from .elastic import QBMOVE_IOTA, QBMOVE_KAPPA, qbmove_preset, qbmove_stiffness
from .params import ArmParams

__all__ = ["ArmParams", "QBMOVE_IOTA", "QBMOVE_KAPPA", "qbmove_preset", "qbmove_stiffness"]
