"""A per-map cache that updates a result for a map that blocks a few more cells than a cached one.

A replan runs on the known map plus the boxes the robot has sensed: a new occupancy every time,
but a superset of a map already seen. The exact tables of a clearance ``c > 0`` (the column
encoding's segment table, the 8-connected graph's moves) only lose entries when cells are
blocked, and the clearance to a union of blocked sets is the smaller of the two clearances. So the
new map's result is the cached map's result, restricted to the cells that still keep ``c`` and to
the segments that keep ``c`` from the added cells (:meth:`MapCache.get`); the update is exact, and
only the entries near the added cells are tested again.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable

import numpy as np

#: Update from a cached map only where it adds at most this share of the map's cells.
MAX_ADDED_SHARE = 0.1


class MapCache:
    """LRU of ``build(occ, c)`` per (occupancy, clearance). A miss with ``c > 0`` whose map is a
    superset of a cached map's (same shape and clearance, at most :data:`MAX_ADDED_SHARE` of the
    cells added) is answered by ``update(parent_occ, parent_value, occ, added, c)``; the parent
    used counts as used (it stays while its supersets are asked for)."""

    def __init__(self, build: Callable[[np.ndarray, float], Any],
                 update: Callable[[np.ndarray, Any, np.ndarray, np.ndarray, float], Any],
                 maxsize: int = 8):
        self.build = build
        self.update = update
        self.maxsize = int(maxsize)
        self._items: OrderedDict[Any, tuple[np.ndarray, Any]] = OrderedDict()
        self.updates = 0     # misses answered by an update (for tests and profiles)

    def get(self, occ: np.ndarray, clearance: float) -> Any:
        occ = np.ascontiguousarray(np.asarray(occ, bool))
        clearance = float(clearance)
        key = (occ.shape, clearance, occ.tobytes())
        hit = self._items.get(key)
        if hit is not None:
            self._items.move_to_end(key)
            return hit[1]
        parent = self._parent(occ, clearance) if clearance > 0 else None
        if parent is None:
            value = self.build(occ, clearance)
        else:
            pkey, (pocc, pvalue), added = parent
            self._items.move_to_end(pkey)
            value = self.update(pocc, pvalue, occ, added, clearance)
            self.updates += 1
        self._items[key] = (occ.copy(), value)
        while len(self._items) > self.maxsize:
            self._items.popitem(last=False)
        return value

    def _parent(self, occ: np.ndarray, clearance: float):
        """``(key, item, added cells)`` of the cached map of the same shape and clearance that
        ``occ`` contains, with the fewest added cells (at most the share), or None."""
        best, best_n = None, int(MAX_ADDED_SHARE * occ.size)
        for key, item in self._items.items():
            shape, c, _ = key
            if shape != occ.shape or c != clearance:
                continue
            pocc = item[0]
            if (pocc & ~occ).any():
                continue
            added = occ & ~pocc
            n = int(np.count_nonzero(added))
            if n <= best_n:
                best, best_n = (key, item, added), n
        return best

    def clear(self) -> None:
        self._items.clear()


def added_squares(added: np.ndarray) -> np.ndarray:
    """Lower-left corners (x, y) of the added blocked cells, float64 ``(N, 2)``."""
    ys, xs = np.nonzero(added)
    return np.stack([xs, ys], 1).astype(np.float64)
