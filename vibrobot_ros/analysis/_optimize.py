"""
scipy.optimize's root finder and scalar minimiser, imported on first use.

scipy.optimize (with the scipy.linalg and scipy.sparse it pulls in) is half of
the import time of every node that imports the analysis at start-up (driver,
planner, velocity, simulator), while most of them never call it or call it
only later; these wrappers defer the import to the first call.
"""

__all__ = ['brentq', 'minimize_scalar']


def brentq(*args, **kwargs):
    """scipy.optimize.brentq."""  # noqa: D401,D403 -- the name of what it wraps
    from scipy.optimize import brentq as solve
    return solve(*args, **kwargs)


def minimize_scalar(*args, **kwargs):
    """scipy.optimize.minimize_scalar."""  # noqa: D401,D403 -- the name of what it wraps
    from scipy.optimize import minimize_scalar as solve
    return solve(*args, **kwargs)
