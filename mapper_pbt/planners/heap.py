"""The one binary min-heap of the searches (A*, distance fields), as numba kernels over a float64[n, 4] array.

An entry is a row (k0, k1, k2, cell), ordered lexicographically: A* pushes (f, h, g, cell) and a distance
field (d, 0, 0, cell), so equal inputs pop in one order and give identical results. The cell index is stored
as a float: exact for any grid below 2**53 cells. ``heap_push`` returns the array, regrown when full, so a
caller that preallocated enough (``SearchScratch``) never allocates. D* Lite keeps its own indexed heap
(decrease-key by cell), a different structure (``dstar_lite``).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _before(a0, a1, a2, a3, b0, b1, b2, b3):
    """(a0, a1, a2, a3) < (b0, b1, b2, b3), lexicographically."""
    if a0 != b0:
        return a0 < b0
    if a1 != b1:
        return a1 < b1
    if a2 != b2:
        return a2 < b2
    return a3 < b3


@numba.njit(cache=True)
def heap_push(keys, size, k0, k1, k2, cell):
    """Push (k0, k1, k2, cell) onto the min-heap ``keys[:size]``; returns (keys, size + 1)."""
    if size == keys.shape[0]:
        grown = np.empty((2 * keys.shape[0] + 16, 4), dtype=np.float64)
        grown[:size] = keys[:size]
        keys = grown
    c = float(cell)
    i = size
    while i > 0:  # move the hole up while the parent sorts after the new entry
        parent = (i - 1) >> 1
        if _before(k0, k1, k2, c, keys[parent, 0], keys[parent, 1], keys[parent, 2], keys[parent, 3]):
            keys[i, 0] = keys[parent, 0]
            keys[i, 1] = keys[parent, 1]
            keys[i, 2] = keys[parent, 2]
            keys[i, 3] = keys[parent, 3]
            i = parent
        else:
            break
    keys[i, 0] = k0
    keys[i, 1] = k1
    keys[i, 2] = k2
    keys[i, 3] = c
    return keys, size + 1


@numba.njit(cache=True)
def heap_pop(keys, size):
    """Pop the smallest entry; returns (k0, k1, k2, cell, size - 1). ``size`` must be > 0."""
    k0, k1, k2 = keys[0, 0], keys[0, 1], keys[0, 2]
    cell = np.int64(keys[0, 3])
    size -= 1
    if size > 0:
        l0, l1, l2, l3 = keys[size, 0], keys[size, 1], keys[size, 2], keys[size, 3]
        i = 0
        while True:  # move the hole down to where the last entry fits
            child = 2 * i + 1
            if child >= size:
                break
            if child + 1 < size and _before(keys[child + 1, 0], keys[child + 1, 1], keys[child + 1, 2],
                                            keys[child + 1, 3], keys[child, 0], keys[child, 1], keys[child, 2],
                                            keys[child, 3]):
                child += 1
            if _before(keys[child, 0], keys[child, 1], keys[child, 2], keys[child, 3], l0, l1, l2, l3):
                keys[i, 0] = keys[child, 0]
                keys[i, 1] = keys[child, 1]
                keys[i, 2] = keys[child, 2]
                keys[i, 3] = keys[child, 3]
                i = child
            else:
                break
        keys[i, 0] = l0
        keys[i, 1] = l1
        keys[i, 2] = l2
        keys[i, 3] = l3
    return k0, k1, k2, cell, size
