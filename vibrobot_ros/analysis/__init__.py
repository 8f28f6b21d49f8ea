"""
Analytic modes of operation of the platform (Sec. 5 of the paper).

Critical speeds (static, closed-orbit, locomotion, tipping/hopping) and the
closed-form stick-slip cycle of pure translation and pure rotation.  SI units:
motor speeds in rad/s (see :func:`rpm_to_rad_s`), steps in m or rad per cycle.
"""

from .critical_speeds import (
    classify, critical_speeds, KINDS, leg_normal_forces, lift_off, LiftOff, MODES, omega_c,
    omega_hop, omega_sl, omega_tip, omega_tip_closed_form, omega_tip_forward_closed_form,
    rad_s_to_rpm, reduced_problem, ReducedProblem, ROTATION, RPM, rpm_to_rad_s,
    TRANSLATION_120, TRANSLATION_240, TRANSLATION_X, upper_limit,
)
from .cycle import (
    covered_limit, CycleSolution, eq38_x_total, eq39_psi_total, psi_total, solve_cycle, x_total,
)
from .inverse import (
    DEFAULT_SPEED_MARGIN, InfeasibleStep, inverse_step, InverseSolution, locomotion_range,
    StepRange,
)

__all__ = [
    'CycleSolution', 'DEFAULT_SPEED_MARGIN', 'InfeasibleStep', 'InverseSolution', 'KINDS',
    'LiftOff', 'MODES', 'RPM', 'ROTATION', 'ReducedProblem', 'StepRange', 'TRANSLATION_120',
    'TRANSLATION_240', 'TRANSLATION_X', 'classify', 'covered_limit', 'critical_speeds',
    'eq38_x_total', 'eq39_psi_total', 'inverse_step', 'leg_normal_forces', 'lift_off',
    'locomotion_range', 'omega_c', 'omega_hop', 'omega_sl', 'omega_tip', 'omega_tip_closed_form',
    'omega_tip_forward_closed_form', 'psi_total', 'rad_s_to_rpm', 'reduced_problem',
    'rpm_to_rad_s', 'solve_cycle', 'upper_limit', 'x_total',
]
