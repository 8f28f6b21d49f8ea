"""
Open-loop motion planning of the platform (Sec. 8), without ROS.

``primitives``: the six translations and two rotations the motors can make;
``planner``: path segments to blocks of identical motor cycles
(:func:`plan_path`) and single step commands (:func:`plan_step_command`);
``paths``: YAML path files (:func:`load_path`); ``correction``: the segment
that closes the gap a segment left, from the measured pose
(:func:`correction_segment`).  The motor speed of every
step comes from ``analysis.inverse_step`` (Newton-Raphson on Eq. 41).
"""

from .correction import correction_segment, pose_error
from .paths import load_path, PATH_OPTIONS
from .planner import (
    DEFAULT_DIRECTION_TOL, Plan, plan_path, plan_step_command, Segment, SEGMENT_KINDS,
    SegmentPlan, StepBlock,
)
from .primitives import (
    nearest_translation, Primitive, PRIMITIVES, rotation_primitive, ROTATIONS,
    translation_primitive, TRANSLATIONS,
)

__all__ = [
    'DEFAULT_DIRECTION_TOL', 'PATH_OPTIONS', 'PRIMITIVES', 'Plan', 'Primitive', 'ROTATIONS',
    'SEGMENT_KINDS', 'Segment', 'SegmentPlan', 'StepBlock', 'TRANSLATIONS', 'correction_segment',
    'load_path', 'nearest_translation', 'plan_path', 'plan_step_command', 'pose_error',
    'rotation_primitive',
    'translation_primitive',
]
