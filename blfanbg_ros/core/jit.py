"""The one compiler every kernel function goes through (numba, ahead of use, cached on disk).

``njit`` is ``numba.njit(cache=True, error_model="numpy")``:

* ``cache=True``: compiled code is written next to the source (``__pycache__``)
  or, where that folder is read-only (a colcon ``install/`` tree), to numba's
  user-wide cache directory (``NUMBA_CACHE_DIR`` if set); numba picks the first
  writable one itself.
* ``error_model="numpy"``: a division by zero gives inf/nan as in numpy, instead
  of raising; the controllers' guards then see the non-finite value and fall
  back to the safe torque (``controllers.control_step``).
* no ``fastmath``: every result is the IEEE result of the operations as written,
  so a run is the same bit for bit in the nodes and in the offline loop.

``NUMBA_DISABLE_JIT=1`` runs the same source as plain Python (for a debugger or
coverage); math errors then raise instead of giving nan, and the Python-facing
wrappers turn those into the same safe output.
"""

from __future__ import annotations

import numba

JIT_DISABLED = bool(numba.config.DISABLE_JIT)


def njit(fn=None, **kwargs):
    """``numba.njit`` with the package's options (see the module docstring)."""
    options = {"cache": True, "error_model": "numpy"}
    options.update(kwargs)
    if fn is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(fn)
