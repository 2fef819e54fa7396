"""The one compiler every kernel function goes through (numba, ahead of use, cached on disk).

``njit`` is ``numba.njit(cache=True, error_model="numpy")``:

* ``cache=True``: compiled code is kept in :func:`cache_dir`, a user cache
  folder named by a hash of the kernel's sources (so an edit never reuses stale
  code, and a read-only install still caches).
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

import hashlib
import os

import numba
from numba.core.caching import UserProvidedCacheLocator

JIT_DISABLED = bool(numba.config.DISABLE_JIT)

_HERE = os.path.dirname(os.path.abspath(__file__))  # this package's core/ folder: its kernels' files live here

# the modules whose compiled code calls into each other (and inlines each other)
KERNEL_MODULES = ("jit", "linalg", "rigid_body", "arm", "gains", "barrier", "rbf", "references", "plant",
                  "controllers", "sensor", "simulation")


def kernel_source_hash() -> str:
    """A hash of every kernel module's source.

    numba checks only a function's own file when it reuses a cached compile, but
    a compiled function carries the code of the kernel functions it calls (and
    inlines); so the cache lives in a folder named by this hash, and an edit to
    any kernel module starts a fresh one instead of running stale code.
    """
    digest = hashlib.sha256()
    for name in KERNEL_MODULES:
        with open(os.path.join(_HERE, name + ".py"), "rb") as f:
            digest.update(f.read())
    return digest.hexdigest()[:16]


def cache_dir() -> str:
    """``$NUMBA_CACHE_DIR`` or ``$XDG_CACHE_HOME/blfanbg_ros`` (``~/.cache``), then ``numba-<source hash>``.

    A user cache directory also serves a read-only install (a colcon ``install/`` tree).
    """
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "blfanbg_ros")
    return os.path.join(base, f"numba-{kernel_source_hash()}")


class PackageCacheLocator(UserProvidedCacheLocator):
    """numba's cache locator for this package's kernels: :func:`cache_dir` itself, whatever the package's path.

    numba's own locator files a function's compiled code under a hash of its source file's absolute path, so a
    second copy of the same sources (a colcon ``install/`` tree beside the checkout, a git worktree) compiled
    everything again, minutes of a cold compile (``test_colcon``: 236 s).  The folder is already named by a hash
    of every kernel module's contents, and numba stamps each file by the hash of its contents (0.68), so copies
    with the same sources can share one cache safely.  Functions outside this package get numba's locators.
    """

    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(numba.config.CACHE_DIR, os.path.basename(_HERE))

    @classmethod
    def from_function(cls, py_func, py_file):
        if os.path.dirname(os.path.abspath(py_file)) != _HERE:
            return None
        return super().from_function(py_func, py_file)


# numba's own list (numba.core.caching._CacheImpl), after ours; a user's NUMBA_CACHE_LOCATOR_CLASSES wins
_NUMBA_LOCATORS = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator", "IPythonCacheLocator",
                   "ZipCacheLocator")

if not JIT_DISABLED:
    numba.config.CACHE_DIR = cache_dir()
    if not numba.config.CACHE_LOCATOR_CLASSES:
        numba.config.CACHE_LOCATOR_CLASSES = ",".join((f"{__name__}.PackageCacheLocator",) + _NUMBA_LOCATORS)


def njit(fn=None, **kwargs):
    """``numba.njit`` with the package's options (see the module docstring).

    Hot helpers are declared ``@njit(inline="always")`` so that they compile
    into their caller's loop.
    """
    options = {"cache": True, "error_model": "numpy"}
    options.update(kwargs)
    if fn is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(fn)


def njit_noalloc(fn=None, **kwargs):
    """:func:`njit` for a kernel that allocates nothing: compiled without numba's reference counting.

    numba counts references to every array a function touches: each argument
    (every array inside a NamedTuple argument), each view (``sample[X_D]``) and
    each tuple field read is an atomic increment and decrement of the array's
    count.  Profiled with ``perf`` (docs/performance.md), those two atomic
    instructions took more than a third of the closed loop's time.  A kernel
    that only reads and writes arrays its caller owns needs no counting, so it
    is compiled with numba's ``_nrt=False`` (its NRT switch; a leading
    underscore, but part of numba's target options since 0.4x).  The compiler
    refuses any allocation in such a kernel (``np.empty``, an array-valued
    slice assignment, ``ravel`` of a view) at compile time, so the promise
    "allocates nothing" is checked, not assumed.  Functions it inlines are
    compiled under the same rule; functions it calls count references as usual.
    """
    kwargs.setdefault("_nrt", False)
    return njit(fn, **kwargs)


def inlined(kernel):
    """The same source as ``kernel``, compiled into each compiled caller (numba ``inline="always"``).

    For a kernel that a loop calls once per step with large NamedTuple arguments: a call passes every field
    of every array in them on the stack (``ControllerParams`` holds 14 arrays and the drive), which cost the
    2-DOF closed loop ~0.25 us a step against ~0.5 us for the control law itself.  ``kernel`` itself stays a
    called function for its other callers (the node's ``controller_compute``), so their compile is unchanged.
    """
    return njit(getattr(kernel, "py_func", kernel), inline="always")


def filled(kernel_into, shape, *args):
    """``kernel_into(*args, out)`` on a new float64 array ``out`` of ``shape``, returned: the allocating form of
    an ``_into`` kernel, for Python callers and tests (compiled loops pass their own scratch)."""
    import numpy as np
    out = np.empty(shape)
    kernel_into(*args, out)
    return out


def bind(dispatcher, *example_args):
    """The compiled entry point of ``dispatcher`` for the types of ``example_args``, to call without dispatch.

    numba's dispatcher types every argument on every call; for NamedTuples of
    many arrays that costs more than the kernel (measured ~15 us of a 24 us
    controller call).  A runner whose argument types never change (it owns its
    arrays) calls the overload's entry point directly.  Without the compiler,
    or if numba's internals differ, the dispatcher itself is returned.
    """
    if JIT_DISABLED:
        return dispatcher
    dispatcher(*example_args)  # compile or load the overload for these types
    try:
        signature = tuple(numba.typeof(a) for a in example_args)
        overload = dispatcher.overloads[signature]
        return overload.entry_point
    except (AttributeError, KeyError, TypeError):
        return dispatcher
