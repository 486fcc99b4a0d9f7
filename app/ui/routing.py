"""Couplings routed around hexagons: a grid search for the FRAM drawing (docs/ui.md, "Routing").

The drawing's plane is cut into square cells; a cell whose centre lies within a hexagon grown by
its aspect circles and a margin is blocked. A coupling leaves its source's O corner along a short
stub, is searched for by A* over the free cells (four directions, a penalty per turn and per cell
another coupling already uses, so couplings bend little and keep apart), and enters its aspect
corner along the corner's outward direction. The cells found are reduced to their turning points
and then to as few straight legs as keep clear of every hexagon (each leg checked against the
blocked cells), so a coupling is a polyline with few turns, drawn with rounded corners.

The search is a weighted A* (its distance to go counted twice), so it heads for the end rather
than fanning out. It runs in a window around the two ends first and widens only when no way is found
there, so its work grows with the coupling's length, not with the drawing; and the whole drawing has a
budget of search steps (:class:`Router`, ``budget``), so a drawing near the size limits is routed
as far as the budget goes and keeps its layout's curves for the rest.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable

SQRT3 = math.sqrt(3.0)

Point = tuple[float, float]

#: the four directions of the grid search: right, down, left, up
STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def in_hexagon(px: float, py: float, cx: float, cy: float, r: float) -> bool:
    """Whether ``(px, py)`` lies inside the flat-topped hexagon of circumradius ``r`` centred at ``(cx, cy)``."""
    dx, dy = abs(px - cx), abs(py - cy)
    return dy <= r * SQRT3 / 2 and dx <= r - dy / SQRT3


class Router:
    """A grid over the drawing with every hexagon (grown to ``r_block``) blocked.

    ``centres`` are the hexagons' centres, ``r_block`` the circumradius each blocks and ``r_hit``
    the one :meth:`crosses` tests against (the hexagon itself, a little grown).
    """

    def __init__(self, centres: dict[str, Point], *, r_block: float, r_hit: float, cell: float = 10.0,
                 turn_cost: float = 4.0, shared_cost: float = 3.0, budget: int = 600_000) -> None:
        if cell <= 0 or r_block <= 0 or r_hit <= 0:
            raise ValueError("cell, r_block and r_hit must be positive")
        self.centres = dict(centres)
        self.r_block, self.r_hit, self.cell = r_block, r_hit, cell
        self.turn_cost, self.shared_cost = turn_cost, shared_cost
        #: the search's heuristic (the grid distance to the end) is weighted: a way a little longer than
        #: the shortest, found in a fraction of the work
        self.greed = 2.0
        #: the search steps left for the whole drawing: past them no more couplings are routed (a
        #: drawing near the size limits keeps its layout's curves for the rest rather than take minutes)
        self.budget = budget
        xs = [x for x, _ in centres.values()] or [0.0]
        ys = [y for _, y in centres.values()] or [0.0]
        pad = r_block + 8 * cell
        self.x0, self.y0 = min(xs) - pad, min(ys) - pad
        self.nx = int((max(xs) + pad - self.x0) / cell) + 1
        self.ny = int((max(ys) + pad - self.y0) / cell) + 1
        #: blocked cell → the hexagons that block it
        self.owners: dict[tuple[int, int], list[str]] = {}
        for uid, (cx, cy) in self.centres.items():
            for i, j in self._cells_near(cx, cy, r_block):
                x, y = self.centre_of(i, j)
                if in_hexagon(x, y, cx, cy, r_block):
                    self.owners.setdefault((i, j), []).append(uid)
        #: the same, flat (cell index ``j·nx + i``), for the search
        self._blocked = bytearray(self.nx * self.ny)
        for i, j in self.owners:
            self._blocked[j * self.nx + i] = 1
        #: how many routed couplings pass through each cell (by flat index)
        self._used_flat: dict[int, int] = {}

    def _cells_near(self, cx: float, cy: float, r: float) -> Iterable[tuple[int, int]]:
        i0, i1 = self.index(cx - r, cy - r), self.index(cx + r, cy + r)
        for i in range(max(0, i0[0]), min(self.nx, i1[0] + 1)):
            for j in range(max(0, i0[1]), min(self.ny, i1[1] + 1)):
                yield i, j

    def index(self, x: float, y: float) -> tuple[int, int]:
        return int((x - self.x0) // self.cell), int((y - self.y0) // self.cell)

    def centre_of(self, i: int, j: int) -> Point:
        return self.x0 + (i + 0.5) * self.cell, self.y0 + (j + 0.5) * self.cell

    def crosses(self, pts: list[Point], allowed: Iterable[str] = (), step: float = 2.0) -> bool:
        """Whether the polyline ``pts`` (sampled every ``step``) passes inside a hexagon (of
        circumradius ``r_hit``) other than those ``allowed``."""
        ok = set(allowed)
        for (ax, ay), (bx, by) in zip(pts, pts[1:], strict=False):
            n = max(1, int(math.hypot(bx - ax, by - ay) / step))
            for k in range(n + 1):
                x, y = ax + (bx - ax) * k / n, ay + (by - ay) * k / n
                for uid in self.owners.get(self.index(x, y), ()):
                    if uid not in ok and in_hexagon(x, y, *self.centres[uid], self.r_hit):
                        return True
        return False

    def _clear(self, a: Point, b: Point, allowed: set[tuple[int, int]]) -> bool:
        """Whether the straight leg from ``a`` to ``b`` keeps to free cells (or ``allowed`` ones)."""
        n = max(1, int(math.hypot(b[0] - a[0], b[1] - a[1]) / (self.cell / 3)))
        for k in range(n + 1):
            c = self.index(a[0] + (b[0] - a[0]) * k / n, a[1] + (b[1] - a[1]) * k / n)
            if c in self.owners and c not in allowed:
                return False
        return True

    def route(self, start: Point, start_dir: Point, end: Point, end_dir: Point,
              stub: float = 26.0) -> list[Point] | None:
        """A polyline from ``start`` (leaving along ``start_dir``) to ``end`` (entering against
        ``end_dir``, the corner's outward direction), clear of every blocked cell between the two
        stubs; None when there is no way."""
        s = (start[0] + start_dir[0] * stub, start[1] + start_dir[1] * stub)
        t = (end[0] + end_dir[0] * stub, end[1] + end_dir[1] * stub)
        a, b = self.index(*s), self.index(*t)
        free_ends = {a, b}
        first = min(range(4), key=lambda d: -(STEPS[d][0] * start_dir[0] + STEPS[d][1] * start_dir[1]))
        last = min(range(4), key=lambda d: (STEPS[d][0] * end_dir[0] + STEPS[d][1] * end_dir[1]))
        span = max(abs(a[0] - b[0]), abs(a[1] - b[1]))
        cells: list[tuple[int, int]] | None = None
        for margin in (12 + span // 2, 40 + span, max(self.nx, self.ny)):
            cells = self._search(a, first, b, last, free_ends, int(margin))
            if cells is not None:
                break
        if cells is None:
            return None
        for i, j in cells:
            k = j * self.nx + i
            self._used_flat[k] = self._used_flat.get(k, 0) + 1
        turns = [self.centre_of(*cells[0])]
        for p, c, nxt in zip(cells, cells[1:], cells[2:], strict=False):
            if (c[0] - p[0], c[1] - p[1]) != (nxt[0] - c[0], nxt[1] - c[1]):
                turns.append(self.centre_of(*c))
        turns.append(self.centre_of(*cells[-1]))
        turns = [s, *turns, t]
        out = [turns[0]]
        i = 0
        while i < len(turns) - 1:  # the farthest turning point in sight, again and again
            j = len(turns) - 1
            while j > i + 1 and not self._clear(turns[i], turns[j], free_ends):
                j -= 1
            out.append(turns[j])
            i = j
        return [start, *out, end]

    def _search(self, a: tuple[int, int], first: int, b: tuple[int, int], last: int,
                free_ends: set[tuple[int, int]], margin: int) -> list[tuple[int, int]] | None:
        """The cells of the cheapest way found from ``a`` (heading ``first``) to ``b`` within ``margin``
        cells of their box; a state is ``(cell index) · 4 + direction``, with cell index ``j·nx + i``."""
        nx = self.nx
        lo_i, hi_i = max(0, min(a[0], b[0]) - margin), min(nx - 1, max(a[0], b[0]) + margin)
        lo_j, hi_j = max(0, min(a[1], b[1]) - margin), min(self.ny - 1, max(a[1], b[1]) + margin)
        blocked = self._blocked
        used = self._used_flat
        ends = {j * nx + i for i, j in free_ends}
        turn, shared, greed = self.turn_cost, self.shared_cost, self.greed
        bi, bj = b
        goal = bj * nx + bi
        moves = [(1, 0, 1), (0, 1, nx), (-1, 0, -1), (0, -1, -nx)]
        start = (a[1] * nx + a[0]) * 4 + first
        best: dict[int, float] = {start: 0.0}
        came: dict[int, int] = {}
        heap = [(greed * (abs(a[0] - bi) + abs(a[1] - bj)), 0.0, start, a[0], a[1])]
        pop, push, inf = heapq.heappop, heapq.heappush, math.inf
        while heap:
            if self.budget <= 0:
                return None
            self.budget -= 1
            _, g, state, i, j = pop(heap)
            if g > best.get(state, inf):
                continue
            cell, d = state >> 2, state & 3
            if cell == goal:
                path = [(i, j)]
                while state in came:
                    state = came[state]
                    c = state >> 2
                    ij = (c % nx, c // nx)
                    if ij != path[-1]:
                        path.append(ij)
                return path[::-1]
            back = (d + 2) & 3
            for nd in range(4):
                if nd == back:
                    continue
                di, dj, step = moves[nd]
                ni, nj = i + di, j + dj
                if ni < lo_i or ni > hi_i or nj < lo_j or nj > hi_j:
                    continue
                nc = cell + step
                if blocked[nc] and nc not in ends:
                    continue
                cost = g + 1.0 + shared * used.get(nc, 0)
                if nd != d:
                    cost += turn
                if nc == goal and nd != last:
                    cost += turn
                key = nc * 4 + nd
                if cost < best.get(key, inf):
                    best[key] = cost
                    came[key] = state
                    push(heap, (cost + greed * (abs(ni - bi) + abs(nj - bj)), cost, key, ni, nj))
        return None
