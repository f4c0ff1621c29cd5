"""A uniform-grid spatial index over axis-aligned boxes (numpy; built in milliseconds).

Items (triangles, segments) are registered in every grid cell their bounding box covers; a
query returns the items registered in the cells a query box covers (a superset of the true
overlaps; callers run exact tests).  Long items are expected to be split by the caller or to
cover a moderate number of cells.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["GridIndex", "cell_keys", "sort_pairs"]

_SHIFT = np.int64(1 << 31)


def cell_keys(
    lo: NDArray[np.float64], hi: NDArray[np.float64], origin: NDArray[np.float64], cell: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(owner row, cell key) for every cell each box ``lo``–``hi`` (N, 2) covers."""
    i0 = np.floor((lo - origin) / cell).astype(np.int64)
    i1 = np.floor((hi - origin) / cell).astype(np.int64)
    nx = i1[:, 0] - i0[:, 0] + 1
    ny = i1[:, 1] - i0[:, 1] + 1
    cnt = nx * ny
    owner = np.repeat(np.arange(lo.shape[0]), cnt)
    k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    nxo = nx[owner]
    cx = i0[owner, 0] + k % nxo
    cy = i0[owner, 1] + k // nxo
    return owner, cx * _SHIFT + cy


def sort_pairs(
    key: NDArray[np.int64], owner: NDArray[np.int64], n_owner: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``key`` sorted, ``owner`` (values in [0, n_owner)) in the same order, ties by owner.

    The (key, owner) pairs are sorted as one integer when that fits in int64 (several times
    faster than a stable argsort), else by a stable argsort of ``key``.
    """
    n = np.int64(max(n_owner, 1))
    if key.size and int(key.min()) >= 0 and int(key.max()) < (1 << 62) // int(n):
        both = np.sort(key * n + owner)
        return both // n, both % n
    order = np.argsort(key, kind="stable")
    return key[order], owner[order]


class GridIndex:
    """Uniform grid over item boxes ``lo``–``hi`` (N, 2), ENU m, with cell size ``cell_m``."""

    def __init__(self, lo: NDArray[np.float64], hi: NDArray[np.float64], cell_m: float) -> None:
        self.cell_m = float(cell_m)
        self.origin = lo.min(axis=0) if lo.shape[0] else np.zeros(2)
        owner, key = cell_keys(lo, hi, self.origin, self.cell_m)
        self._keys, self._owner = sort_pairs(key, owner, lo.shape[0])
        head = np.ones(self._keys.size, bool)
        head[1:] = self._keys[1:] != self._keys[:-1]
        start = np.nonzero(head)[0]
        self._ukeys = self._keys[start]
        self._ustart = np.append(start, self._keys.size)
        self._cells: dict[int, NDArray[np.int64]] = {}
        # the populated cell range: queries are clamped to it, so a huge query box (a radius of
        # 1e10 m, a far point) costs no more than one over the whole index
        if self._ukeys.size:
            cx = self._ukeys // _SHIFT
            cy = self._ukeys - cx * _SHIFT
            self._range = (int(cx.min()), int(cy.min()), int(cx.max()), int(cy.max()))
        else:
            self._range = (0, 0, -1, -1)

    def cell(self, ix: int, iy: int) -> NDArray[np.int64]:
        """Items registered in cell (ix, iy) (memoised; do not modify the result)."""
        key = ix * int(_SHIFT) + iy
        items = self._cells.get(key)
        if items is None:
            uk = self._ukeys
            a = int(np.searchsorted(uk, key))
            if a < uk.size and int(uk[a]) == key:
                items = self._owner[self._ustart[a]:self._ustart[a + 1]]
            else:
                items = np.zeros(0, np.int64)
            if len(self._cells) >= 1 << 20:  # queries far and wide: keep the memo bounded
                self._cells.clear()
            self._cells[key] = items
        return items

    def query_cells(self, i0x: int, i0y: int, i1x: int, i1y: int) -> NDArray[np.int64]:
        """Items registered in cells [i0x, i1x] x [i0y, i1y] (may repeat)."""
        rx0, ry0, rx1, ry1 = self._range
        i0x, i0y = max(int(i0x), rx0), max(int(i0y), ry0)
        i1x, i1y = min(int(i1x), rx1), min(int(i1y), ry1)
        if i1x < i0x or i1y < i0y:
            return np.zeros(0, np.int64)
        if (i1x - i0x + 1) * (i1y - i0y + 1) <= 9:
            cells = [self.cell(cx, cy) for cx in range(i0x, i1x + 1) for cy in range(i0y, i1y + 1)]
            cells = [c for c in cells if c.size]
            if not cells:
                return np.zeros(0, np.int64)
            return np.concatenate(cells) if len(cells) > 1 else cells[0]
        parts = []
        uk, us, ow = self._ukeys, self._ustart, self._owner
        for cx in range(i0x, i1x + 1):
            base = cx * int(_SHIFT)
            a = np.searchsorted(uk, base + i0y, side="left")
            b = np.searchsorted(uk, base + i1y, side="right")
            if b > a:
                parts.append(ow[us[a]:us[b]])
        if not parts:
            return np.zeros(0, np.int64)
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def query_box(self, x0: float, y0: float, x1: float, y1: float) -> NDArray[np.int64]:
        """Unique items whose cells meet the box [x0, x1] x [y0, y1] (ENU m)."""
        c = self.cell_m
        ox, oy = float(self.origin[0]), float(self.origin[1])
        ids = self.query_cells(int(np.floor((x0 - ox) / c)), int(np.floor((y0 - oy) / c)),
                               int(np.floor((x1 - ox) / c)), int(np.floor((y1 - oy) / c)))
        return np.unique(ids) if ids.size > 1 else ids

    def query_point(self, x: float, y: float) -> NDArray[np.int64]:
        """Items registered in the cell holding (x, y)."""
        c = self.cell_m
        ix = int(np.floor((x - float(self.origin[0])) / c))
        iy = int(np.floor((y - float(self.origin[1])) / c))
        return self.cell(ix, iy)

    def query_boxes(self, lo: NDArray[np.float64], hi: NDArray[np.float64]
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(query row, item) pairs for many boxes at once (unique pairs)."""
        q_owner, q_key = cell_keys(lo, hi, self.origin, self.cell_m)
        a = np.searchsorted(self._ukeys, q_key, side="left")
        found = (a < self._ukeys.size) & (self._ukeys[np.minimum(a, self._ukeys.size - 1)] == q_key)
        q_owner, a = q_owner[found], a[found]
        s0 = self._ustart[a]
        cnt = self._ustart[a + 1] - s0
        qi = np.repeat(q_owner, cnt)
        k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        items = self._owner[np.repeat(s0, cnt) + k]
        n = np.int64(max(int(self._owner.max(initial=0)) + 1, 1))
        key = np.unique(qi * n + items)
        return key // n, key % n
