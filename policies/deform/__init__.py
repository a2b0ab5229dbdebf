"""The DEFORM expert, one module per stage of the paper's pipeline (Sections IV-VI)."""

from .config import AssignmentConfig, ControlConfig, DeformConfig, GoalConfig, MPCConfig, SelectionConfig, WidthConfig
from .policy import DeformPolicy

__all__ = [
    "DeformPolicy",
    "DeformConfig",
    "WidthConfig",
    "GoalConfig",
    "SelectionConfig",
    "AssignmentConfig",
    "ControlConfig",
    "MPCConfig",
]
