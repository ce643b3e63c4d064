"""Packed kernel arguments: many arrays copied into one buffer per dtype plus a layout
table, so a compiled kernel takes a few arguments instead of one per array (the numba
dispatcher's cost per call grows with the number of array arguments, ~0.08 us each here),
and the compiled views that take them apart again.

Also :func:`preload`, which loads a kernel's compiled code before a run's loop starts.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def preload(fn, *args) -> None:
    """Load ``fn``'s compiled code for arguments typed like ``args`` (from the cache, or
    compile it) without running it, so that its first real call costs what the others do.
    A wrapped kernel (no ``compile``, e.g. a bench's timer) is left alone.

    Parameters
    ----------
    fn : numba dispatcher (or any callable; one without ``compile`` is left alone).
    *args : example arguments, whose numba types select the signature to load.
    """
    compile_ = getattr(fn, "compile", None)
    if compile_ is not None:
        from numba import typeof

        compile_(tuple(typeof(a) for a in args))


# ====================================================================== packed arguments

#: dtypes :func:`pack` accepts, in the order of its buffers.
PACK_DTYPES = (np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_))


def pack(arrays) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], list[np.ndarray]]:
    """Copy ``arrays`` (float64 / int64 / bool, 1-3 dimensions) into one flat buffer per
    dtype, so that a kernel takes 4 arguments instead of one per array (each array argument
    costs the dispatcher ~0.08 us per call).

    Parameters
    ----------
    arrays : iterable of float64 / int64 / bool arrays (or array-likes) with 1-3 dimensions.

    Returns
    -------
    (fb, ib, bb, lay) : the float64, int64 and bool buffers (1-d) and ``lay`` (len(arrays),
        4) int64 rows [offset in its dtype's buffer, d0, d1, d2] (missing dims 1).
    views : the copies, in input order, as C-contiguous views of the buffers with the input
        shapes (the owners use these from now on, so the kernel's in-place updates are
        theirs).

    Raises
    ------
    ValueError : an array is not float64 / int64 / bool, or not 1-3 dimensional.
    """
    arrays = [np.asarray(a) for a in arrays]
    sizes = [0, 0, 0]
    lay = np.ones((len(arrays), 4), np.int64)
    kinds = []
    for j, a in enumerate(arrays):
        if a.dtype not in PACK_DTYPES or not 1 <= a.ndim <= 3:
            raise ValueError(f"pack: array {j} is {a.dtype} {a.ndim}-d; need float64 / int64 / "
                             f"bool with 1-3 dimensions")
        kd = PACK_DTYPES.index(a.dtype)
        kinds.append(kd)
        lay[j, 0] = sizes[kd]
        lay[j, 1:1 + a.ndim] = a.shape
        sizes[kd] += a.size
    bufs = [np.zeros(sz, dt) for sz, dt in zip(sizes, PACK_DTYPES)]
    views = []
    for j, (a, kd) in enumerate(zip(arrays, kinds)):
        o = int(lay[j, 0])
        v = bufs[kd][o:o + a.size].reshape(a.shape)
        v[...] = a
        views.append(v)
    return (bufs[0], bufs[1], bufs[2], lay), views


def check_replacement(old, new) -> None:
    """Raise ValueError unless the arrays ``new`` can replace ``old`` in an owner's kernel
    state: same count and, array by array, same shape, dtype and values, C-contiguous.

    Parameters
    ----------
    old : iterable of arrays, the owner's current kernel state.
    new : iterable of arrays, the replacements (same order).

    Raises
    ------
    ValueError : the counts differ, or an array of ``new`` does not match its ``old`` one.
    """
    old, new = tuple(old), tuple(new)
    if len(new) != len(old):
        raise ValueError(f"need {len(old)} arrays, got {len(new)}")
    for j, (a, b) in enumerate(zip(old, new)):
        if (type(b) is not np.ndarray or b.shape != a.shape or b.dtype != a.dtype
                or not b.flags.c_contiguous or not np.array_equal(a, b, equal_nan=True)):
            raise ValueError(f"array {j} does not match the kernel state array it replaces")


@njit(cache=True)
def _v1(buf, lay, j):
    """Packed array j as a 1-d view (see :func:`pack`)."""
    o = lay[j, 0]
    return buf[o:o + lay[j, 1]]


@njit(cache=True)
def _v2(buf, lay, j):
    """Packed array j as a 2-d view."""
    o, d0, d1 = lay[j, 0], lay[j, 1], lay[j, 2]
    return buf[o:o + d0 * d1].reshape((d0, d1))


@njit(cache=True)
def _v3(buf, lay, j):
    """Packed array j as a 3-d view."""
    o, d0, d1, d2 = lay[j, 0], lay[j, 1], lay[j, 2], lay[j, 3]
    return buf[o:o + d0 * d1 * d2].reshape((d0, d1, d2))
