"""compliant-ilc: iterative learning control for the swing-up of underactuated compliant arms."""

from .model import ArmParams, QBMOVE_IOTA, QBMOVE_KAPPA, qbmove_preset, qbmove_stiffness

__version__ = "0.1.0"

__all__ = ["ArmParams", "QBMOVE_IOTA", "QBMOVE_KAPPA", "qbmove_preset", "qbmove_stiffness"]
