"""The DEFORM expert, one module per stage of the paper's pipeline (Sections IV-VI)."""

from .config import AssignmentConfig, ControlConfig, DeformConfig, GoalConfig, MPCConfig, SelectionConfig, WidthConfig
from .policy import PROFILES, DeformPolicy, contact_guard
from .stages import Controller, ExpertState, MPCController, ShapeDecision, ShapeStage, WidthSelection, slot_offsets

__all__ = [
    "DeformPolicy",
    "PROFILES",
    "contact_guard",
    "DeformConfig",
    "WidthConfig",
    "GoalConfig",
    "SelectionConfig",
    "AssignmentConfig",
    "ControlConfig",
    "MPCConfig",
    "ExpertState",
    "ShapeDecision",
    "ShapeStage",
    "Controller",
    "WidthSelection",
    "MPCController",
    "slot_offsets",
]
