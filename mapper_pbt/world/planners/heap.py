"""The one binary min-heap of the searches (A*, distance fields), as numba kernels over four parallel arrays.

An entry is (k0, k1, k2, cell) in ``keys_0[i], keys_1[i], keys_2[i], cells[i]``, ordered lexicographically:
A* pushes (f, h, g, cell) (the world's tolerant searches (f, h, 0, cell)), a distance field (d, 0, 0, cell),
so equal inputs pop in one order and give identical results. ``heap_push`` needs a free slot
(``size < len(cells)``): a preallocated ``SearchScratch`` holds 8 slots per cell, as many as a search with a
consistent heuristic can push, so the hot loop never allocates (a search that would overflow says so
instead). D* Lite keeps its own indexed heap (decrease-key by cell), a different structure (``dstar_lite``).
"""

from __future__ import annotations

import numba


@numba.njit(cache=True, inline="always")
def heap_push(keys_0, keys_1, keys_2, cells, size, k0, k1, k2, cell):
    """Push (k0, k1, k2, cell) onto the min-heap of ``size`` entries (``size < len(cells)``); returns size + 1."""
    i = size
    while i > 0:  # move the hole up while the parent sorts after the new entry
        parent = (i - 1) >> 1
        if (k0, k1, k2, cell) < (keys_0[parent], keys_1[parent], keys_2[parent], cells[parent]):
            keys_0[i] = keys_0[parent]
            keys_1[i] = keys_1[parent]
            keys_2[i] = keys_2[parent]
            cells[i] = cells[parent]
            i = parent
        else:
            break
    keys_0[i] = k0
    keys_1[i] = k1
    keys_2[i] = k2
    cells[i] = cell
    return size + 1


@numba.njit(cache=True, inline="always")
def heap_pop(keys_0, keys_1, keys_2, cells, size):
    """Pop the smallest entry; returns (k0, k1, k2, cell, size - 1). ``size`` must be > 0."""
    k0, k1, k2, cell = keys_0[0], keys_1[0], keys_2[0], cells[0]
    size -= 1
    if size > 0:
        l0, l1, l2, l3 = keys_0[size], keys_1[size], keys_2[size], cells[size]
        i = 0
        while True:  # move the hole down to where the last entry fits
            child = 2 * i + 1
            if child >= size:
                break
            right = child + 1
            if right < size and ((keys_0[right], keys_1[right], keys_2[right], cells[right])
                                 < (keys_0[child], keys_1[child], keys_2[child], cells[child])):
                child = right
            if (keys_0[child], keys_1[child], keys_2[child], cells[child]) < (l0, l1, l2, l3):
                keys_0[i] = keys_0[child]
                keys_1[i] = keys_1[child]
                keys_2[i] = keys_2[child]
                cells[i] = cells[child]
                i = child
            else:
                break
        keys_0[i] = l0
        keys_1[i] = l1
        keys_2[i] = l2
        cells[i] = l3
    return k0, k1, k2, cell, size
