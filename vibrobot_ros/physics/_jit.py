"""
Optional compilation of the hot kernels with numba.

The kernels are written in a scalar, numba-compatible subset of Python.  With
numba installed (a declared dependency) they are compiled once and cached; set
``VIBROBOT_NO_JIT=1`` to run the very same code as plain Python (slow, for
debugging).  The results are identical up to floating-point evaluation order.

numba's on-disk cache checks only the timestamp of the file that defines a
function, not of the jitted functions it calls in other modules, so an edit
to e.g. friction.py would leave integrator.advance running stale code.  The
cache therefore lives in a directory named after a hash of every source file
of this package (``$VIBROBOT_NUMBA_CACHE_DIR`` or
``$XDG_CACHE_HOME/vibrobot_ros/numba-<hash>``): any change to the physics
gets a fresh cache.

Reference counting.  numba's runtime (NRT) counts references to arrays with
atomic increments and decrements, and emits them for every array view a
kernel takes (``ws[0:3]``, ``wk[5, :3]``, a reshape) and for views passed to
another kernel; across function calls its pruning pass cannot remove them.
In these small kernels, which work on views of one preallocated workspace,
those atomic operations took about 60 % of the run time.  The kernels never
allocate and never return arrays, so ``jit`` compiles them without the NRT
(numba's ``_nrt=False`` option): views are then plain pointers, and an
allocation slipped into a kernel fails loudly at compile time.  The two
entry points that allocate their scratch arrays (``jit_alloc``) keep it.  If
a numba release drops the option, the kernels are compiled with the NRT as
before (same results, slower).
"""

import hashlib
import os

__all__ = ['CACHE_DIR', 'jit', 'jit_alloc', 'JIT_ENABLED']

JIT_ENABLED = os.environ.get('VIBROBOT_NO_JIT', '') in ('', '0')
CACHE_DIR = None


def _sources_hash():
    """Hash of the contents of every .py file of vibrobot_ros/physics."""
    here = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha256()
    for name in sorted(os.listdir(here)):
        if name.endswith('.py'):
            digest.update(name.encode())
            with open(os.path.join(here, name), 'rb') as stream:
                digest.update(stream.read())
    return digest.hexdigest()[:16]


if JIT_ENABLED:
    try:
        import numba
        from numba import njit as _njit
    except ImportError:  # pragma: no cover - numba is a declared dependency
        JIT_ENABLED = False

if JIT_ENABLED:
    base = os.environ.get('VIBROBOT_NUMBA_CACHE_DIR') or os.path.join(
        os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache'),
        'vibrobot_ros')
    CACHE_DIR = os.path.join(base, 'numba-' + _sources_hash())
    try:
        os.makedirs(CACHE_DIR, exist_ok=True)
        numba.config.CACHE_DIR = CACHE_DIR
        _CACHE = True
    except OSError:     # read-only home: compile at every start instead
        _CACHE = False

    try:
        from numba.core.options import DefaultOptions
        _NO_NRT = {'_nrt': False} if hasattr(DefaultOptions, '_nrt') else {}
    except ImportError:  # pragma: no cover - numba internals moved
        _NO_NRT = {}

    def jit(function):
        """Compile a kernel that does not allocate (cached, no fastmath, no NRT)."""
        return _njit(cache=_CACHE, fastmath=False, nogil=True, **_NO_NRT)(function)

    def jit_alloc(function):
        """Compile a kernel that allocates arrays (cached, no fastmath, with the NRT)."""
        return _njit(cache=_CACHE, fastmath=False, nogil=True)(function)
else:
    def jit(function):
        """Return ``function`` unchanged (numba disabled)."""
        return function

    jit_alloc = jit
