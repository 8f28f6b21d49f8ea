"""
Optional compilation of the hot kernels with numba.

The kernels are written in a scalar, numba-compatible subset of Python.  With
numba installed (a declared dependency) they are compiled once and cached; set
``VIBROBOT_NO_JIT=1`` to run the very same code as plain Python (slow, for
debugging).  The results are identical up to floating-point evaluation order.
"""

import os

__all__ = ['jit', 'JIT_ENABLED']

JIT_ENABLED = os.environ.get('VIBROBOT_NO_JIT', '') in ('', '0')

if JIT_ENABLED:
    try:
        from numba import njit as _njit
    except ImportError:  # pragma: no cover - numba is a declared dependency
        JIT_ENABLED = False

if JIT_ENABLED:
    def jit(function):
        """Compile ``function`` with numba (cached, no fastmath: bit-reproducible)."""
        return _njit(cache=True, fastmath=False, nogil=True)(function)
else:
    def jit(function):
        """Return ``function`` unchanged (numba disabled)."""
        return function
