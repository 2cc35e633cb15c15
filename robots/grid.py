"""The occupancy grid and the paths over it: A* between two points, then smoothing into waypoints.

The grid is conservative: a cell is occupied when *any* point of it is closer than
the inflation distance (robot radius + margin) to a wall or a solid thing, so a
robot centred anywhere in a free cell clears everything by at least the inflation
distance.  Segments are checked exactly against the cells they touch, so a path
whose segments are free keeps that clearance all along.

Everything here is pure and deterministic: no randomness, no clocks, ties broken
by index.  :mod:`robots.planning` uses it to route each robot to its approach point.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from world.scene import Scene, Thing

__all__ = ["MAX_WAYPOINTS", "WAYPOINT_SPACING", "Grid", "Point", "astar", "smooth"]

Point = tuple[float, float]

MAX_WAYPOINTS = 40  # per path, before the message bound lowers it further
WAYPOINT_SPACING = 0.25  # m, the largest gap between consecutive waypoints (unless MAX_WAYPOINTS forbids it)

_EPS = 1e-9


def _sdf(xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64], thing: Thing) -> npt.NDArray[np.float64]:
    """Signed distance from each point to ``thing`` (negative inside)."""
    dx, dy = xs - thing.x, ys - thing.y
    if thing.shape == "circle":
        return np.hypot(dx, dy) - thing.size
    c, s = math.cos(thing.theta), math.sin(thing.theta)
    qx = np.abs(c * dx + s * dy) - thing.size
    qy = np.abs(-s * dx + c * dy) - thing.size
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    return np.asarray(outside + inside, dtype=np.float64)


class Grid:
    """A square occupancy grid over the arena ``[-half, half]^2``; ``occupied[i, j]``: cell i along x, j along y.

    Cells are ``resolution`` m wide; ``occupied`` (copied) must have one entry per cell.
    ``inflation`` is how far obstacles were grown (robot radius plus margin), kept so that
    discs added later are grown alike.  Usually built by :meth:`from_scene`.
    """

    __slots__ = ("_centres", "half", "inflation", "n", "occupied", "resolution")

    def __init__(self, half: float, resolution: float, occupied: npt.NDArray[np.bool_], inflation: float) -> None:
        if not (half > 0 and resolution > 0):
            raise ValueError(f"half and resolution must be positive, got {half!r}, {resolution!r}")
        n = math.ceil(2 * half / resolution - _EPS)
        if occupied.shape != (n, n):
            raise ValueError(f"expected an occupancy array of shape {(n, n)}, got {occupied.shape}")
        self.half = float(half)
        self.resolution = float(resolution)
        self.n = n
        self.occupied = occupied.astype(bool, copy=True)
        self.inflation = float(inflation)
        self._centres = -self.half + (np.arange(n) + 0.5) * self.resolution

    @property
    def half_diagonal(self) -> float:
        """Half a cell's diagonal: added to a clearance tested at cell centres, so any cell it touches counts."""
        return self.resolution * math.sqrt(0.5)

    def _mesh(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        xs, ys = np.meshgrid(self._centres, self._centres, indexing="ij")
        return xs, ys

    @staticmethod
    def from_scene(
        scene: Scene,
        robot_radius: float,
        *,
        resolution: float = 0.05,
        margin: float = 0.03,
        ignore_robots: Iterable[int] = (),
        include_robots: bool = False,
    ) -> Grid:
        """The walls and the solid things of ``scene``, inflated by ``robot_radius + margin``.

        Robots are obstacles only with ``include_robots`` (and then not those in ``ignore_robots``).
        """
        if robot_radius < 0 or margin < 0:
            raise ValueError(f"robot_radius and margin must be >= 0, got {robot_radius!r}, {margin!r}")
        inflation = robot_radius + margin
        half = scene.half
        n = math.ceil(2 * half / resolution - _EPS)
        centres = -half + (np.arange(n) + 0.5) * resolution
        lo, hi = centres - resolution / 2, centres + resolution / 2
        wall = (lo < -half + inflation) | (hi > half - inflation)
        occupied = wall[:, None] | wall[None, :]
        grid = Grid(half, resolution, occupied, inflation)
        skip = set(ignore_robots)
        xs, ys = grid._mesh()
        reach = inflation + grid.half_diagonal
        for thing in scene.things:
            if thing.kind == "robot" and (not include_robots or thing.ident in skip):
                continue
            grid.occupied |= _sdf(xs, ys, thing) <= reach
        return grid

    def with_discs(self, centres: Iterable[Point], radius: float) -> Grid:
        """A copy with discs of ``radius`` (e.g. robots standing there) added as obstacles, inflated like the rest."""
        grid = Grid(self.half, self.resolution, self.occupied, self.inflation)
        xs, ys = grid._mesh()
        reach = radius + self.inflation + self.half_diagonal
        for cx, cy in centres:
            grid.occupied |= np.hypot(xs - cx, ys - cy) <= reach
        return grid

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """The cell holding the point (clamped to the grid)."""
        i = math.floor((x + self.half) / self.resolution)
        j = math.floor((y + self.half) / self.resolution)
        return min(max(i, 0), self.n - 1), min(max(j, 0), self.n - 1)

    def center(self, i: int, j: int) -> Point:
        """The arena point at the centre of cell (i, j)."""
        return float(self._centres[i]), float(self._centres[j])

    def free(self, i: int, j: int) -> bool:
        """Is (i, j) a cell of the grid with no obstacle in it?"""
        return 0 <= i < self.n and 0 <= j < self.n and not bool(self.occupied[i, j])

    def inside(self, x: float, y: float) -> bool:
        """Is the point within the arena?"""
        return -self.half <= x <= self.half and -self.half <= y <= self.half

    def point_free(self, x: float, y: float) -> bool:
        """Is the point within the arena, in a free cell: may a robot's centre stand there?"""
        return self.inside(x, y) and self.free(*self.cell(x, y))

    def nearest_free(self, i: int, j: int) -> tuple[int, int] | None:
        """The free cell nearest to cell (i, j) (by centre distance, ties to the lowest index); None if none."""
        fi, fj = np.nonzero(~self.occupied)
        if fi.size == 0:
            return None
        k = int(np.argmin((fi - i) ** 2 + (fj - j) ** 2))
        return int(fi[k]), int(fj[k])

    def segment_cells(self, a: Point, b: Point) -> set[tuple[int, int]]:
        """Every cell the closed segment a-b touches (including cells it only grazes at a corner or an edge)."""
        ax, ay = (a[0] + self.half) / self.resolution, (a[1] + self.half) / self.resolution
        bx, by = (b[0] + self.half) / self.resolution, (b[1] + self.half) / self.resolution
        ts = [np.array([0.0, 1.0])]
        for s, e in ((ax, bx), (ay, by)):
            if abs(e - s) > _EPS:
                lines = np.arange(math.floor(min(s, e)) + 1, math.ceil(max(s, e)))
                ts.append((lines - s) / (e - s))
        t = np.concatenate(ts)
        px, py = ax + t * (bx - ax), ay + t * (by - ay)
        cells: set[tuple[int, int]] = set()
        tiny = 1e-7
        for ox in (-tiny, tiny):
            for oy in (-tiny, tiny):
                ci = np.clip(np.floor(px + ox), 0, self.n - 1).astype(int)
                cj = np.clip(np.floor(py + oy), 0, self.n - 1).astype(int)
                cells.update(zip(ci.tolist(), cj.tolist(), strict=True))
        return cells

    def segment_free(self, a: Point, b: Point) -> bool:
        """Whether every cell the segment touches is free (and both ends are inside the arena)."""
        if not (self.inside(*a) and self.inside(*b)):
            return False
        return all(not self.occupied[i, j] for i, j in self.segment_cells(a, b))


# --------------------------------------------------------------------------- search


_SQRT2 = math.sqrt(2.0)
_MOVES = (
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, _SQRT2),
    (1, -1, _SQRT2),
    (-1, 1, _SQRT2),
    (-1, -1, _SQRT2),
)


def _free_cell(grid: Grid, p: Point) -> tuple[int, int] | None:
    c = grid.cell(p[0], p[1])
    return c if grid.free(*c) else grid.nearest_free(*c)


def astar(grid: Grid, start: Point, goal: Point) -> list[Point] | None:
    """A shortest 8-connected path over free cells (no corner cutting), octile heuristic; None if there is none.

    The path is ``start``, the cell centres and ``goal``; an occupied start or
    goal cell is replaced by the nearest free cell (so the first or last leg
    then leaves or enters the obstacle's inflation).  Ties go to the lower
    heuristic, then the lower cell index, so the result is deterministic.
    """
    s = _free_cell(grid, start)
    g = _free_cell(grid, goal)
    if s is None or g is None:
        return None
    n = grid.n
    occ: list[bool] = grid.occupied.ravel().tolist()
    si, gi = s[0] * n + s[1], g[0] * n + g[1]
    gx, gy = g

    def octile(i: int, j: int) -> float:
        dx, dy = abs(i - gx), abs(j - gy)
        return dx + dy + (_SQRT2 - 2) * min(dx, dy)

    cost = [math.inf] * (n * n)
    parent = [-1] * (n * n)
    closed = [False] * (n * n)
    cost[si] = 0.0
    h0 = octile(*s)
    heap: list[tuple[float, float, int]] = [(h0, h0, si)]
    while heap:
        _, _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        if cur == gi:
            break
        closed[cur] = True
        ci, cj = divmod(cur, n)
        base = cost[cur]
        for di, dj, step in _MOVES:
            ni, nj = ci + di, cj + dj
            if not (0 <= ni < n and 0 <= nj < n):
                continue
            nxt = ni * n + nj
            if occ[nxt] or closed[nxt]:
                continue
            if di and dj and (occ[ci * n + nj] or occ[ni * n + cj]):
                continue
            ng = base + step
            if ng < cost[nxt] - _EPS:
                cost[nxt] = ng
                parent[nxt] = cur
                h = octile(ni, nj)
                heapq.heappush(heap, (ng + h, h, nxt))
    else:
        return None
    cells = [gi]
    while cells[-1] != si:
        cells.append(parent[cells[-1]])
    cells.reverse()
    path: list[Point] = [(float(start[0]), float(start[1]))]
    path += [grid.center(*divmod(c, n)) for c in cells]
    path.append((float(goal[0]), float(goal[1])))
    return _dedupe(path)


def _dedupe(path: Sequence[Point]) -> list[Point]:
    out: list[Point] = []
    for p in path:
        if not out or p != out[-1]:
            out.append(p)
    return out


def smooth(
    path: Sequence[Point],
    grid: Grid,
    *,
    spacing: float = WAYPOINT_SPACING,
    max_points: int = MAX_WAYPOINTS,
) -> list[Point]:
    """Line-of-sight shortcutting, then resampling to waypoints at most ``spacing`` apart.

    Shortcuts are taken only where :meth:`Grid.segment_free` holds, so a free
    path stays free; the first and last points are kept exactly.  When the
    resampled path would have more than ``max_points`` waypoints the spacing
    grows (the corners are always kept, so a path with very many corners can
    still exceed it).
    """
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points!r}")
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing!r}")
    pts = _dedupe([(float(x), float(y)) for x, y in path])
    if len(pts) <= 1:
        return pts
    corners = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = i + 1
        while j + 1 < len(pts) and grid.segment_free(pts[i], pts[j + 1]):
            j += 1
        corners.append(pts[j])
        i = j
    lengths = [math.dist(a, b) for a, b in itertools.pairwise(corners)]
    step = spacing
    while sum(max(1, math.ceil(seg / step - _EPS)) for seg in lengths) + 1 > max_points:
        if all(math.ceil(seg / step - _EPS) <= 1 for seg in lengths):
            break
        step *= 1.1
    out = [corners[0]]
    for (a, b), seg in zip(itertools.pairwise(corners), lengths, strict=True):
        parts = max(1, math.ceil(seg / step - _EPS))
        for m in range(1, parts):
            f = m / parts
            out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
        out.append(b)
    return out
