"""The land-air amphibious world of Jiang et al., "Global Path Planning for Land-Air Amphibious
Biomimetic Robot Based on Improved PPO" (Biomimetics 2026), in numpy. In the paper's order: the
world and the robot (§2, Table 1), the map geometry (occupancy, exact ray casting, several maps
at once), the map generator (§5.1), the Markov decision process (§4.1, the reward of Eq. 10-17
in one function), `python env.py --bench`. The default task, "paper", is the paper's world;
"learnable" (TASKS), the trainer's, holds the kit's measured deviations (the planner: planner.py).
"""

import argparse
import math
import time
from dataclasses import dataclass, fields
from types import SimpleNamespace

import numpy as np

# == §2 and Table 1: the world and the robot ============================================
# Every constant here is a default of EnvConfig.
MAP_SIZE = (50.0, 50.0, 20.0)  # x, y, z extent in metres (Table 1)
START = (5.0, 5.0, 0.0)  # the paper's figures differ: the kit uses one start and goal on all maps
GOAL = (45.0, 45.0, 0.0)
TINY = 1e-30  # stands in for a zero direction component in ray casting
EPS = 1e-10  # obstacles grow by this much for ray casting (see Map)

# The 11 LiDAR directions of §4.1.1 as (azimuth, elevation) in degrees in the heading frame: front,
# left, right, front-left, front-right, front-up, front-down,
# front-upper-left, -upper-right, -lower-left, -lower-right.
LIDAR_ANGLES = np.radians(
    [
        (0, 0),
        (90, 0),
        (-90, 0),
        (45, 0),
        (-45, 0),
        (0, 45),
        (0, -45),
        (45, 45),
        (-45, 45),
        (45, -45),
        (-45, -45),
    ]
)
LIDAR_COS_EL, LIDAR_SIN_EL, N_RAYS = (
    np.cos(LIDAR_ANGLES[:, 1]),
    np.sin(LIDAR_ANGLES[:, 1]),
    len(LIDAR_ANGLES),
)
STATE = (
    ("position", 3),
    ("velocity", 3),
    ("goal", 4),
    ("lidar", N_RAYS),
)  # §4.1.1, part by part (name, numbers)
OBS_DIM, ACT_DIM = sum(n for _, n in STATE), 3  # §4.1.1 state, §4.1.2 action


@dataclass
class EnvConfig:
    """Every constant of the environment, with the paper's value as default (task "paper")."""

    v_ground: float = 1.0  # §2.1 ground speed, m/s
    v_air: float = 2.0  # §2.1 flight speed, m/s
    c_ground: float = 46.4  # Eq. 1 ground energy, J/m
    c_air: float = 270.3  # Eq. 1 flight energy, J/m
    flight_z: float = 0.2  # §5.3 flight mode above this height, m
    freeze_s: float = 2.0  # §2.1 tracks fold in 2 s: a mode change freezes the robot
    dt: float = 1.0  # time step, s (not in the paper: the kit's choice)
    lidar_range: float = 10.0  # §4.1.1 LiDAR range, m (not in the paper: the kit's choice)
    goal_local: float = (
        0.0  # if > 0, 2 more inputs: the goal's x, y offset clipped to +-this, in its units, m
    )
    goal_radius: float = 1.0  # success within this distance of the goal, m
    max_steps: int = 800  # Table 2 maximum steps per episode (truncation)
    eta: float = 1.0  # Eq. 10 distance reward coefficient
    lam_alt: float = 5.0  # Eq. 11 altitude penalty coefficient (lambda)
    delta: float = 0.2  # Eq. 11 altitude threshold, m
    mu: float = 100.0  # Eq. 12 collision penalty
    k_time: float = 0.1  # Eq. 13 time penalty per step
    xi: float = 0.1  # Eq. 14 smoothness coefficient
    beta: float = 50.0  # Eq. 15 obstacle traversal coefficient
    sigma_over: float = 0.5  # Eq. 15 width of the traversal bell, m^2
    r_goal: float = 800.0  # Eq. 16 terminal reward
    energy_cost: float = (
        0.0  # not the paper's: r -= energy_cost * the step's Eq. 1 energy in kJ (0: off)
    )
    traversal: str = (
        "literal"  # Eq. 15 as written ("literal") or potential-based ("potential", see reward)
    )
    wall_ahead: float = 5.0  # L_obstacle = 1 within this distance before an uncrossed wall
    wall_clearance: float = 0.5  # h_obs = wall height + this clearance, m
    alt_near_wall: float = 1.0  # factor on Eq. 11 while L_obstacle = 1 (0: suspended there)
    energy_near_wall: float = (
        1.0  # factor on the energy cost while L_obstacle = 1 (0: suspended there)
    )
    gamma: float = 0.995  # discount of the potential-based shaping (match the trainer)
    start_jitter: float = 0.0  # start drawn on the ground within this radius, m
    goal_jitter: float = 0.0  # goal drawn on the ground within this radius, m
    explore_starts: float = 0.0  # share of episodes with an exploring start (training only):
    explore_range: float = 10.0  # ... on the ground at most this far in front of a wall, m,
    explore_air: float = 0.0  # ... or, for this share of them, in the air 0.25-1.5 m above the wall


# The named tasks, as EnvConfig overrides: "paper" is EnvConfig as it stands; "learnable" the kit's
# deviations.
TASKS = {
    "paper": {},
    "learnable": dict(
        traversal="potential",  # Eq. 15 potential-based: hovering at h_obs earns nothing
        sigma_over=2.0,  # a wider Eq. 15 bell: the first metres of a climb pay
        alt_near_wall=0.0,  # no Eq. 11 altitude penalty while a wall is ahead
        goal_local=5.0,  # the goal's x, y offset clipped to +-5 m in the state
        explore_starts=0.75,
        explore_air=0.5,  # exploring starts in front of the walls
        start_jitter=1.5,
        goal_jitter=1.5,
    ),
}  # start and goal drawn within 1.5 m


def is_int(v):
    """An integer, Python's or numpy's (a bool is not one: True is not a count or a seed)."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


RULES = {
    "num_envs": (lambda v: v >= 1, "at least 1"),
    "max_steps": (lambda v: v >= 1, "at least 1"),
    "traversal": (lambda v: v in ("literal", "potential"), "'literal' or 'potential'"),
    "dt": (lambda v: v > 0, "> 0 s"),
    "sigma_over": (lambda v: v > 0, "> 0 m^2"),
    "gamma": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "goal_local": (lambda v: v >= 0, "a distance >= 0 m (0: off)"),
    **dict.fromkeys(("energy_cost", "energy_near_wall"), (lambda v: v >= 0, ">= 0 (0: off)")),
    **dict.fromkeys(("start_jitter", "goal_jitter"), (lambda v: v >= 0, "a radius >= 0 m")),
    **dict.fromkeys(
        ("explore_starts", "explore_air"), (lambda v: 0 <= v <= 1, "a share in [0, 1]")
    ),
}


def clip_actions(a):
    """§4.1.2: clip each component to [-1, 1], then scale into the unit ball."""
    a = np.clip(a, -1.0, 1.0)
    return a / np.maximum(np.sqrt((a * a).sum(-1, keepdims=True)), 1.0)


def segment_energy(p0, p1, c_ground=46.4, c_air=270.3, flight_z=0.2):
    """Eq. 1 for segments p0 -> p1 (arrays (..., 3)): flight cost if either end flies."""
    length = np.linalg.norm(np.asarray(p1, float) - p0, axis=-1)
    flying = (np.asarray(p0)[..., 2] > flight_z) | (np.asarray(p1)[..., 2] > flight_z)
    return length * np.where(flying, c_air, c_ground), length, flying


# == Map geometry: occupancy and exact ray casting ======================================
# Vectorised over any number of points, rays and maps. Boxes are axis-aligned, cylinders vertical.
def _slab(rel_lo, rel_hi, inv):
    """Entry and exit distances of a ray through the slab lo <= x <= hi along one axis."""
    t1, t2 = rel_lo * inv, rel_hi * inv
    return np.minimum(t1, t2), np.maximum(t1, t2)


def _box_hits(o, inv, b):
    """Slab method for boxes b = (xmin, ymin, zmin, xmax, ymax, zmax), each an array
    (..., K); o and inv = 1/direction are (x, y, z) arrays (..., 1). Returns the entry
    distance (..., K): inf for a miss, 0 for a ray starting inside."""
    nx, fx = _slab(b[0] - o[0], b[3] - o[0], inv[0])
    ny, fy = _slab(b[1] - o[1], b[4] - o[1], inv[1])
    nz, fz = _slab(b[2] - o[2], b[5] - o[2], inv[2])
    t_near, t_far = np.maximum(np.maximum(nx, ny), nz), np.minimum(np.minimum(fx, fy), fz)
    return np.where((t_near <= t_far) & (t_far >= 0), np.maximum(t_near, 0.0), np.inf)


def _cylinder_hits(o, d, inv, c):
    """Vertical cylinders c = (cx, cy, r, zmin, zmax), each (..., K): the quadratic in x, y
    for the side, a slab in z for the caps. o, d, inv as in _box_hits."""
    ox, oy = o[0] - c[0], o[1] - c[1]  # origin relative to the axis
    a, b, cc = d[0] * d[0] + d[1] * d[1], ox * d[0] + oy * d[1], ox * ox + oy * oy - c[2] * c[2]
    disc, vertical = b * b - a * cc, a < 1e-12
    sq, inv_a = np.sqrt(np.maximum(disc, 0.0)), 1.0 / np.where(vertical, 1.0, a)
    t_in, t_out = (
        np.where(vertical, -np.inf, (-b - sq) * inv_a),
        np.where(vertical, np.inf, (-b + sq) * inv_a),
    )
    side = np.where(vertical, cc <= 0, disc >= 0)
    nz, fz = _slab(c[3] - o[2], c[4] - o[2], inv[2])
    t_near, t_far = np.maximum(t_in, nz), np.minimum(t_out, fz)
    return np.where(side & (t_near <= t_far) & (t_far >= 0), np.maximum(t_near, 0.0), np.inf)


class Map:
    """A 50 x 50 x 20 m world: boxes (nb, 6: xmin, ymin, zmin, xmax, ymax, zmax), vertical
    cylinders (nc, 5: cx, cy, r, zmin, zmax), and `walls`, the indices of the boxes that
    are cross-map walls (each spans the map and cuts every ground route)."""

    def __init__(
        self, boxes=(), cylinders=(), walls=(), start=START, goal=GOAL, size=MAP_SIZE, name="custom"
    ):
        self.boxes, self.cylinders = (
            np.asarray(boxes, float).reshape(-1, 6),
            np.asarray(cylinders, float).reshape(-1, 5),
        )
        self.walls = np.asarray(walls, int).reshape(-1)
        self.start, self.goal = np.asarray(start, float), np.asarray(goal, float)
        self.size, self.name = np.asarray(size, float), name
        if np.any(self.boxes[:, 3:] < self.boxes[:, :3]) or np.any(self.cylinders[:, 2] <= 0):
            raise ValueError("Map: a box has max < min or a cylinder a radius <= 0")
        if np.any((self.walls < 0) | (self.walls >= len(self.boxes))):
            raise ValueError("Map: a wall index does not name a box")
        # Cross-map walls: the thin horizontal axis and the side the goal lies on.
        w = self.boxes[self.walls]
        self.wall_axis = np.argmin(w[:, 3:5] - w[:, 0:2], axis=1)
        lo, hi = (w[np.arange(len(w)), self.wall_axis + k] for k in (0, 3))
        self.wall_sign = np.where(self.goal[self.wall_axis] > hi, 1.0, -1.0)
        self.wall_near = np.where(self.wall_sign > 0, lo, hi)  # face toward the start
        self.wall_far = np.where(self.wall_sign > 0, hi, lo)  # face toward the goal
        self.wall_height = w[:, 5]
        self._lists, self._lattices = {}, {}

    def occupied(self, points, which=0):
        """True where a point (..., 3) is inside an obstacle (closed sets), outside the map
        in x or y, or above the ceiling. The floor z = 0 is not an obstacle. which: in a
        MapStack, each point's map (..., as points)."""
        p = np.asarray(points, float)
        flat, (X, Y, Z) = p.reshape(-1, 3), self.size
        w, out = np.broadcast_to(which, p.shape[:-1]).reshape(-1), np.empty(len(flat), bool)
        for i in range(0, len(flat), 8192):  # in chunks, to bound the (points, obstacles) arrays
            q, (b, c) = flat[i : i + 8192], self._obstacles(w[i : i + 8192])
            x = q[:, None, :]  # against each obstacle: b (..., boxes, 6), c (..., cylinders, 5)
            occ = (q[:, 0] < 0) | (q[:, 0] > X) | (q[:, 1] < 0) | (q[:, 1] > Y) | (q[:, 2] > Z)
            occ |= ((x >= b[..., :3]) & (x <= b[..., 3:])).all(-1).any(1)
            r2 = (x[..., 0] - c[..., 0]) ** 2 + (x[..., 1] - c[..., 1]) ** 2
            in_c = (r2 <= c[..., 2] ** 2) & (x[..., 2] >= c[..., 3]) & (x[..., 2] <= c[..., 4])
            out[i : i + 8192] = occ | in_c.any(1)
        return out.reshape(p.shape[:-1])

    def _obstacles(self, which):
        """The boxes and cylinders points on maps which are tested against (one map: all)."""
        return self.boxes, self.cylinders

    # Culling: a ray of length <= r can only reach obstacles within r of its origin, so
    # each 2.5 m cell of the floor keeps the list of those, for r = 2 m (a step's
    # segment) and r = 10 m (the LiDAR); rays test only their cell's list.
    CULL_REACHES, CULL_CELL = (2.0, 10.0), 2.5

    def _cells(self, kind, reach):
        """Per floor cell, the obstacles of this kind within reach of it: their parameters (6 or 5,
        n + 1, the last a far-away dummy: no cell's list is empty), the lists one after another
        (ids), their counts and starts."""
        if (kind, reach) not in self._lists:  # every reach's lists at once: one distance table
            p = self.boxes if kind == "box" else self.cylinders
            fp_lo, fp_hi = (
                (p[:, :2], p[:, 3:5])
                if kind == "box"
                else (p[:, :2] - p[:, 2:3], p[:, :2] + p[:, 2:3])
            )
            n = int(math.ceil(self.size[0] / self.CULL_CELL))
            lo = (
                np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
                * self.CULL_CELL
            )
            gap = np.maximum(
                0,
                np.maximum(fp_lo[None] - (lo + self.CULL_CELL)[:, None], lo[:, None] - fp_hi[None]),
            )
            dist = np.hypot(gap[..., 0], gap[..., 1])
            pad = np.vstack([p, np.full(p.shape[1], 1e6)]).T.copy()
            # Grown by EPS: a ray lying exactly in a face plane then touches the closed box,
            # whichever face.
            pad[[0, 1, 2] if kind == "box" else [3]] -= EPS
            pad[[3, 4, 5] if kind == "box" else [4]] += EPS
            for r in {reach, *self.CULL_REACHES}:
                near = dist <= r
                cell, ids = np.nonzero(np.column_stack([near, ~near.any(1)]))
                counts = np.bincount(cell, minlength=n * n)
                self._lists[kind, r] = pad, ids, counts, np.cumsum(counts) - counts
        return self._lists[kind, reach]

    def _pairs(self, cell, kind, max_range):
        """(ray origin, obstacle) pairs to test for M origins in these cells (M,): the obstacles'
        parameters (6 or 5, P), each pair's origin (P,), where each origin's run starts (M,), for
        np.minimum.reduceat."""
        reach = next((r for r in self.CULL_REACHES if max_range <= r), np.inf)
        pad, ids, counts, first = self._cells(kind, reach)
        k = counts[cell]
        owner, starts = np.repeat(np.arange(len(cell)), k), np.cumsum(k) - k  # grouped by origin
        return (
            pad[:, ids[np.repeat(first[cell] - starts, k) + np.arange(len(owner))]],
            owner,
            starts,
        )

    def raycast(self, origins, directions, max_range, which=0):
        """Distance along each ray to the first obstacle, side boundary or ceiling, at most
        max_range (a number, or an array broadcasting to the rays); a ray reaching the floor
        first reads max_range, one starting inside an obstacle or outside the map 0. origins
        and directions (..., 3) broadcast: origins (N, 1, 3), directions (N, 11, 3) cast 11
        rays from each of N points. which: in a MapStack, each origin's map (..., as origins)."""
        o, d = np.asarray(origins, float), np.asarray(directions, float)
        shape = np.broadcast_shapes(o.shape, d.shape)[:-1]
        # Rays sharing an origin (a length-1 axis of origins) are kept together: (M, R).
        # From here on every array is coordinate-first: o (3, M, 1), d (3, M, R).
        group = o.ndim >= 2 and o.shape[-2] == 1 and len(shape) >= 1
        R, o_shape = (shape[-1], shape[:-1] + (1,)) if group else (1, shape)
        o = np.broadcast_to(o, o_shape + (3,)).reshape(-1, 3).T[..., None]
        d = np.moveaxis(np.broadcast_to(d, shape + (3,)).reshape(-1, R, 3), -1, 0)
        d = d / np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        inv = 1.0 / np.where(d == 0.0, TINY, d)
        X, Y, Z = self.size
        # Side boundaries and ceiling; an origin outside the map reads 0.
        t_hit = np.minimum(
            np.maximum((-EPS - o[0]) * inv[0], (X + EPS - o[0]) * inv[0]),
            np.maximum((-EPS - o[1]) * inv[1], (Y + EPS - o[1]) * inv[1]),
        )
        t_hit = np.minimum(t_hit, np.where(inv[2] > 0, (Z + EPS - o[2]) * inv[2], np.inf))
        outside = (o[0] < 0) | (o[0] > X) | (o[1] < 0) | (o[1] > Y) | (o[2] > Z)
        t_hit = np.where(outside, 0.0, t_hit)  # (M, R)
        t_floor = np.where(d[2] < 0, -o[2] * inv[2], np.inf)
        reach = float(max_range) if np.ndim(max_range) == 0 else float(np.max(max_range))
        n = int(math.ceil(X / self.CULL_CELL))
        ij = np.minimum(np.maximum((o[:2, :, 0] * (1 / self.CULL_CELL)).astype(np.intp), 0), n - 1)
        cell = (
            ij[0] * n + ij[1] + np.broadcast_to(which, o_shape).reshape(-1) * (n * n)
        )  # map k's cells after k maps'
        for kind, params in (("box", self.boxes), ("cylinder", self.cylinders)):
            if len(params) == 0:
                continue
            p, owner, starts = self._pairs(cell, kind, reach)
            po, pinv = o[:, owner], np.take(inv, owner, axis=1)  # (3, P, 1), (3, P, R)
            t = (
                _box_hits(po, pinv, p[..., None])
                if kind == "box"
                else _cylinder_hits(po, np.take(d, owner, axis=1), pinv, p[..., None])
            )
            t_hit = np.minimum(t_hit, np.minimum.reduceat(t, starts, axis=0))
        t = np.where(t_floor < t_hit, np.inf, t_hit).reshape(shape)
        return np.where(np.isinf(t), max_range, np.minimum(t, max_range))

    def footprint(self, resolution=0.1):
        """The floor's raster cells under an obstacle (their mean: Table 1's density)."""
        return footprint(self.boxes, self.cylinders, self.size, resolution)[0]


def fp_box(boxes=(), cylinders=()):
    """Each obstacle's footprint's bounding box on the floor, boxes first:
    [(xlo, ylo, xhi, yhi)]."""
    return [(b[0], b[1], b[3], b[4]) for b in boxes] + [
        (c[0] - c[2], c[1] - c[2], c[0] + c[2], c[1] + c[2]) for c in cylinders
    ]


def footprint(boxes, cylinders, size=MAP_SIZE, resolution=0.1, out=None):
    """The floor's raster cells under these obstacles (with out: marked in it), and how many of them
    it newly marks."""
    xs, ys = (np.arange(resolution / 2, n, resolution) for n in size[:2])
    fp, new = np.zeros((len(xs), len(ys)), bool) if out is None else out, 0
    cut = lambda v, lo, hi: slice(
        np.searchsorted(v, lo, "left"), np.searchsorted(v, hi, "right")
    )  # lo <= v <= hi
    for b in boxes:
        cells = fp[cut(xs, b[0], b[3]), cut(ys, b[1], b[4])]  # a view into fp
        new += cells.size - np.count_nonzero(cells)
        cells[...] = True
    for c in cylinders:  # within its square only
        i, j = cut(xs, c[0] - c[2], c[0] + c[2]), cut(ys, c[1] - c[2], c[1] + c[2])
        inside = (xs[i, None] - c[0]) ** 2 + (ys[None, j] - c[1]) ** 2 <= c[2] ** 2
        new += np.count_nonzero(inside & ~fp[i, j])
        fp[i, j] |= inside
    return fp, new


class MapStack(Map):
    """Maps of one size and wall count as one geometry, for robots on different maps:
    occupied and raycast take which, each point's or origin's map. Each map has a slot of fixed
    capacity: its obstacles (map k's j-th box is box k * capacity + j; unused rows a far-away
    dummy) and its floor cells' lists (map k's cell c is cell k * cells + c), so replace rewrites
    only the replaced maps' slots (a fresh map's episode start) and every other map's numbers stay
    as they are; the slots grow, all rebuilt, when a map outgrows them. start, goal and the walls'
    arrays are stacked (K, ...)."""

    WALLS = ("wall_axis", "wall_sign", "wall_near", "wall_far", "wall_height")
    KINDS = dict(box=6, cylinder=5)  # the numbers that describe one obstacle

    def __init__(self, maps):
        self.maps = list(maps)
        if not self.maps:
            raise ValueError("MapStack: give one or more Maps")
        self.size, self.walls_per_map, self._lattices = (
            self.maps[0].size,
            len(self.maps[0].walls),
            {},
        )
        self._check(self.maps)
        self._build()

    def _check(self, maps):
        if any(
            not isinstance(m, Map)
            or np.any(m.size != self.size)
            or len(m.walls) != self.walls_per_map
            for m in maps
        ):
            raise ValueError(
                "MapStack: give one or more Maps that share their size and their "
                "number of cross-map walls"
            )

    @staticmethod
    def _room(n):
        """A slot's size for at most n: a quarter more, so that a new map seldom outgrows it."""
        return n + (n + 3) // 4

    def _build(self):
        """Every slot from the maps, with room for more than the most any map holds."""
        maps, K = self.maps, len(self.maps)
        self.capacity = {
            kind: self._room(max(len(m.boxes if kind == "box" else m.cylinders) for m in maps))
            for kind in self.KINDS
        }
        self.list_room, self._lists = {}, {}
        far = lambda kind: np.full(self.KINDS[kind], 1e6)
        self.boxes, self.cylinders = (
            np.tile(far(kind), (K * self.capacity[kind], 1)) for kind in self.KINDS
        )
        for key in ("start", "goal") + self.WALLS:
            setattr(self, key, np.stack([getattr(m, key) for m in maps]))
        self._write(np.arange(K))

    def _write(self, slots):
        """Slots `slots` from self.maps: obstacles, walls, start and goal, the cell lists made."""
        for k in slots:
            m = self.maps[k]
            for kind, own in (("box", m.boxes), ("cylinder", m.cylinders)):
                c = self.capacity[kind]
                rows = self.boxes if kind == "box" else self.cylinders
                rows[k * c : k * c + len(own)], rows[k * c + len(own) : (k + 1) * c] = own, 1e6
            for key in ("start", "goal") + self.WALLS:
                getattr(self, key)[k] = getattr(m, key)
        for kind, reach in list(self._lists):
            self._write_lists(kind, reach, slots)

    def _write_lists(self, kind, reach, slots):
        pad, ids, counts, first = self._lists[kind, reach]
        room, cells, c = (
            self.list_room[kind, reach],
            len(counts) // len(self.maps),
            self.capacity[kind],
        )
        for k in slots:
            own_pad, own_ids, own_counts, own_first = self.maps[k]._cells(kind, reach)
            n = own_pad.shape[1] - 1  # the map's own obstacles; column n is its far-away dummy
            pad[:, k * c : k * c + n] = own_pad[:, :n]
            pad[:, k * c + n : (k + 1) * c] = pad[:, -1:]
            # each cell's list at the cell's own place (room ids each), the dummy the stack's last
            at = np.repeat(np.arange(cells) * room + k * cells * room - own_first, own_counts)
            stacked = np.where(own_ids < n, own_ids + k * c, len(pad[0]) - 1)
            ids[at + np.arange(len(own_ids))], counts[k * cells : (k + 1) * cells] = (
                stacked,
                own_counts,
            )

    def replace(self, slots, maps):
        """Maps `maps` in the slots `slots` (the other maps' numbers do not change)."""
        self._check(maps)
        for k, m in zip(slots, maps, strict=True):
            self.maps[k] = m
        fits = all(
            len(m.boxes) <= self.capacity["box"]
            and len(m.cylinders) <= self.capacity["cylinder"]
            and all(
                m._cells(kind, reach)[2].max() <= self.list_room[kind, reach]
                for kind, reach in self._lists
            )
            for m in maps
        )
        self._build() if not fits else self._write(np.asarray(slots))

    def _cells(self, kind, reach):
        if (kind, reach) not in self._lists:  # made once, then rewritten slot by slot
            own = [m._cells(kind, reach) for m in self.maps]
            cells, K, c = len(own[0][2]), len(self.maps), self.capacity[kind]
            self.list_room[kind, reach] = room = self._room(max(o[2].max() for o in own))
            pad = np.tile(own[0][0][:, -1:], K * c + 1)  # the far-away dummy everywhere
            first = np.arange(K * cells) * room
            self._lists[kind, reach] = (
                pad,
                np.zeros(K * cells * room, np.intp),
                np.zeros(K * cells, np.intp),
                first,
            )
            self._write_lists(kind, reach, range(K))
        return self._lists[kind, reach]

    def _obstacles(self, which):
        """Each point's own map's slot, (points, capacity, 6) and (points, capacity, 5)."""
        K, cb, cc = len(self.maps), self.capacity["box"], self.capacity["cylinder"]
        return self.boxes.reshape(K, cb, 6)[which], self.cylinders.reshape(K, cc, 5)[which]

    @property
    def name(self):
        return "+".join(m.name for m in self.maps)

    def at(self, which):
        """The walls of each robot's map (N, W), for the reward."""
        return SimpleNamespace(**{key: getattr(self, key)[which] for key in self.WALLS})


# == §5.1 and Table 1: the map generator ================================================
# Seeded, so Env 1-3 are the same on every machine; another seed gives an unseen map of the class.
PAPER_MAPS = {  # density (footprint share), cluster count, cross-map wall heights
    1: dict(density=0.03, clusters=4, wall_heights=(1.0,), seed=1001),
    2: dict(density=0.04, clusters=5, wall_heights=(1.0, 1.5), seed=1002),
    3: dict(density=0.05, clusters=6, wall_heights=(1.5, 2.0), seed=1003),
}
WALL_THICKNESS = 0.5
CLEAR_ZONE = 3.0  # no obstacle within this distance of start and goal (the kit's choice)
KINDS, ODDS = ("cylinder", "cuboid", "wall", "irregular"), (0.35, 0.35, 0.15, 0.15)
# the odds summed up to each kind: a draw u picks the first kind whose sum exceeds u, as
# rng.choice(KINDS, p=ODDS) does with the same draw (its sums, its u), in a tenth of its time
KIND_CDF = np.cumsum(ODDS) / np.cumsum(ODDS)[-1]


def _random_obstacle(rng, centre):
    """One obstacle of Table 1 near a cluster centre: a cylinder, a cuboid, a wall
    segment, or an irregular L, T or U shape made of boxes."""
    x, y = centre + rng.normal(0.0, 3.5, 2)
    kind = KINDS[int(KIND_CDF.searchsorted(rng.random(), side="right"))]
    if kind == "cylinder":
        return [], [[x, y, rng.uniform(0.5, 2.0), 0.0, rng.uniform(1.0, 5.0)]]
    if kind == "cuboid":
        (a, b, h) = rng.uniform(1.0, 3.0, 3)
        return [[x - a / 2, y - b / 2, 0, x + a / 2, y + b / 2, h]], []
    if kind == "wall":
        length, h = rng.uniform(3.0, 8.0), rng.uniform(1.0, 3.0)
        if rng.random() < 0.5:
            return [[x - length / 2, y - 0.25, 0, x + length / 2, y + 0.25, h]], []
        return [[x - 0.25, y - length / 2, 0, x + 0.25, y + length / 2, h]], []
    arm, t, h = rng.uniform(2.0, 5.0), rng.uniform(0.5, 1.0), rng.uniform(1.0, 4.0)
    bar = [x, y, 0, x + arm, y + t, h]  # the base of L, T and U
    shape = "LTU"[rng.integers(3)]  # rng.choice(["L", "T", "U"]), the same draw
    if shape == "L":
        return [bar, [x, y, 0, x + t, y + arm, h]], []
    if shape == "T":
        m = x + arm / 2 - t / 2
        return [bar, [m, y, 0, m + t, y + arm, h]], []
    return [bar, [x, y, 0, x + t, y + arm, h], [x + arm - t, y, 0, x + arm, y + arm, h]], []


def make_map(env_id, seed=None, wall_heights=None):
    """Env 1, 2 or 3 (§5.1, Fig. 11). seed=None gives the fixed paper map; another seed an
    unseen map of the same class. wall_heights overrides the cross-map wall heights."""
    if env_id not in PAPER_MAPS:
        raise ValueError(f"make_map: unknown env id {env_id!r} (choose 1, 2 or 3)")
    spec = PAPER_MAPS[env_id]
    heights = spec["wall_heights"] if wall_heights is None else tuple(wall_heights)
    if len(heights) != len(spec["wall_heights"]):
        raise ValueError(f"make_map: env {env_id} has {len(spec['wall_heights'])} cross-map walls")
    if not all(0 < h < MAP_SIZE[2] for h in heights):
        raise ValueError(
            f"make_map: each cross-map wall height must lie in (0, {MAP_SIZE[2]:g}) m, "
            f"got {list(heights)}"
        )
    if seed is not None and not (is_int(seed) and seed >= 0):
        raise ValueError(f"make_map: the map seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(spec["seed"] if seed is None else seed + 7919 * env_id)
    X, Y = MAP_SIZE[:2]
    # Cross-map walls: thin in x, spanning the whole map in y, so every route from start
    # to goal crosses each of them (two walls are parallel: two separate hops).
    bands = [(20.0, 28.0)] if len(heights) == 1 else [(15.0, 21.0), (29.0, 35.0)]
    boxes = [
        [x, 0, 0, x + WALL_THICKNESS, Y, h]
        for x, h in zip([rng.uniform(*band) for band in bands], heights, strict=True)
    ]
    walls, cylinders = list(range(len(boxes))), []
    fp, filled = footprint(boxes, ())
    near_wall = [
        (x0 - 1.0, y0 - 1.0, x1 + 1.0, y1 + 1.0) for x0, y0, x1, y1 in fp_box(boxes)
    ]  # keep 1 m off the walls
    centres = rng.uniform(8.0, 42.0, (spec["clusters"], 2))
    while filled / fp.size < spec["density"]:  # the footprint's share
        b, c = _random_obstacle(rng, centres[rng.integers(len(centres))])
        parts = fp_box(
            b, c
        )  # (in plain numbers: this loop runs at every episode of a fresh-maps run)
        if (
            min(min(p[0], p[1]) for p in parts) < 0.5
            or max(max(p[2], p[3]) for p in parts) > X - 0.5
            or any(
                p[0] <= w[2] and p[1] <= w[3] and p[2] >= w[0] and p[3] >= w[1]
                for p in parts
                for w in near_wall
            )
            or min(
                math.hypot(max(0, p[0] - x, x - p[2]), max(0, p[1] - y, y - p[3]))
                for p in parts
                for x, y in (START[:2], GOAL[:2])
            )
            < CLEAR_ZONE
        ):
            continue
        boxes, cylinders = boxes + b, cylinders + c
        filled += footprint(b, c, out=fp)[1]
    return Map(
        boxes, cylinders, walls, name=f"env{env_id}" + ("" if seed is None else f"-seed{seed}")
    )


# Map seeds by use (beyond the paper), each the range lo <= seed < hi, disjoint: maps to train on,
# validation maps to choose settings on, test maps to report on. (The unseen maps of a fixed-map run
# are seeds 1, 2, ...)
MAP_SEEDS = dict(train=(1_000_000, 2_000_000), validation=(10_000, 20_000), test=(20_000, 30_000))


def map_pool(env_id, maps=None, num_envs=1):
    """The maps of an env's episodes (AmphibiousEnv's maps); fresh: the paper map in each env until
    the first reset."""
    if (
        maps is None
        or isinstance(maps, (list, tuple))
        and maps
        and all(isinstance(m, Map) for m in maps)
    ):
        return list(maps or [env_id if isinstance(env_id, Map) else make_map(env_id)])
    if isinstance(env_id, Map) or not (
        isinstance(maps, str) and maps == "fresh" or is_int(maps) and maps >= 1
    ):
        raise ValueError(
            "AmphibiousEnv: maps must be None, a list of Maps, or a count K >= 1 or 'fresh' with "
            f"env_id 1, 2 or 3; got {maps!r}"
        )
    return [make_map(env_id)] * num_envs if maps == "fresh" else maps_of(env_id, "train", maps)


def maps_of(env_id, use, k):
    """The first k maps of env_id's class among the seeds for this use (MAP_SEEDS), never
    beyond its range."""
    if not (isinstance(use, str) and use in MAP_SEEDS):
        raise ValueError(
            f"maps_of: use must be one of {', '.join(map(repr, MAP_SEEDS))}, got {use!r}"
        )
    lo, hi = MAP_SEEDS[use]
    if not (is_int(k) and 0 <= k <= hi - lo):
        raise ValueError(
            f"maps_of: k must be an integer in [0, {hi - lo}] (the {use} seeds {lo}-{hi - 1}), "
            f"got {k!r}"
        )
    return [make_map(env_id, seed=lo + i) for i in range(k)]


# == §4.1: the Markov decision process ==================================================
# The whole reward (Eq. 10-17) is one function.
def traversal_bell(m, pos, cfg):
    """Per cross-map wall (N, W) of map m (or of each robot's map, MapStack.at): crossed yet,
    L_obstacle * exp(-(z - h_obs)^2 / sigma) of Eq. 15, and L_obstacle (1 while the uncrossed
    wall lies within wall_ahead metres)."""
    along = np.take_along_axis(
        pos, np.broadcast_to(m.wall_axis, pos.shape[:1] + np.shape(m.wall_axis)[-1:]), 1
    )  # (N, W)
    crossed = (along - m.wall_far) * m.wall_sign > 0
    ahead = (m.wall_near - along) * m.wall_sign <= cfg.wall_ahead
    h_obs = m.wall_height + cfg.wall_clearance
    near = ~crossed & ahead  # L_obstacle
    bell = near * np.exp(-((pos[:, 2:3] - h_obs) ** 2) / cfg.sigma_over)
    return crossed, bell, near


def traversal_potential(m, pos, cfg):
    """The kit's potential for Eq. 15: Phi(s) = beta * sum over walls of
    (1 if crossed, else the bell)."""
    crossed, bell, _ = traversal_bell(m, pos, cfg)
    return cfg.beta * (crossed + bell).sum(-1)


def reward(cfg, m, pos, D_prev, D, collided, success, a, a_prev, phi_prev, energy):
    """The reward (Eq. 17) of N robots now at pos (N, 3), D_prev and D from the goal before
    and after the step, a and a_prev this and the last step's clipped actions, energy the
    step's Eq. 1 energy in J; also Phi(s') and the terms by name. Eq. 15 "literal" pays
    beta * L_obstacle * bell every step, as the paper writes it (hovering at h_obs farms it);
    "potential" gamma Phi(s') - Phi(s) (Ng et al. 1999), beta once per wall. Phi is not zeroed
    at a terminal state: a crash just after a crossing keeps beta (Ng et al. need Phi = 0)."""
    crossed, bell, near = traversal_bell(m, pos, cfg)
    phi = cfg.beta * (crossed + bell).sum(-1)  # Phi(s')
    r_distance = cfg.eta * (D_prev - D)  # Eq. 10
    ahead = near.any(-1)  # L_obstacle = 1
    r_altitude = (
        -cfg.lam_alt
        * np.maximum(0.0, pos[:, 2] - cfg.delta)
        * np.where(ahead, cfg.alt_near_wall, 1.0)
    )  # Eq. 11
    r_collision = -cfg.mu * collided  # Eq. 12
    r_time = np.full(len(D), -cfg.k_time)  # Eq. 13
    r_smooth = -cfg.xi * ((a - a_prev) ** 2).sum(-1)  # Eq. 14
    if cfg.traversal == "literal":
        r_traversal = cfg.beta * bell.sum(-1)  # Eq. 15
    else:
        r_traversal = cfg.gamma * phi - phi_prev  # Eq. 15, potential
    r_terminal = cfg.r_goal * success  # Eq. 16
    r_energy = (
        -cfg.energy_cost * energy / 1000.0 * np.where(ahead, cfg.energy_near_wall, 1.0)
    )  # not the paper's
    total = (
        r_distance
        + r_altitude
        + r_collision
        + r_time
        + r_smooth
        + r_traversal
        + r_terminal
        + r_energy
    )  # Eq. 17
    return (
        total,
        phi,
        dict(
            distance=r_distance,
            altitude=r_altitude,
            collision=r_collision,
            time=r_time,
            smooth=r_smooth,
            traversal=r_traversal,
            terminal=r_terminal,
            energy=r_energy,
        ),
    )


TOTALS = (
    "steps",
    "return",
    "path_length",
    "flight_length",
    "ground_length",
    "energy_J",
    "mode_switches",
    "smoothness",
)


class AmphibiousEnv:
    """num_envs robots stepped together, in the conventions of Gymnasium's vector
    environments with same-step autoreset: an env whose episode ends in a step is reset in
    the same call. task is "paper" (the default) or "learnable" (TASKS); overrides
    (EnvConfig's fields) win over it. Arrays are shaped (num_envs, ...); obs_low, obs_high
    and act_low, act_high bound an observation and an action. The map: env_id (a Map, or
    Env 1-3's paper map), or with maps (beyond the paper) a list of Maps, K (the first K
    training maps of env_id's class) or "fresh" (a new training map every episode); env i
    starts on map i mod K, later episodes draw theirs; env.map is None then. seed a list of
    seeds (a population): one member per seed, each with num_envs envs of its own (env.num_envs
    is their sum, member k's the k-th block) and its own generator, so that each member's envs
    run exactly as an AmphibiousEnv of num_envs envs with that seed alone would.

    info["done"]      terminated | truncated
    info["totals"]    the running totals (TOTALS) of the episode in progress (0 in a reset env)
    info["final"]     the finished episode's TOTALS, success, collision, truncated and final
                      position, meaningful where info["done"] (NaN elsewhere, the flags False)
    info["final_obs"] the observation after the step before any reset: where info["done"],
                      the finished episode's last one (it bootstraps truncation)
    info["position"]  positions after the step (a reset env's new start)
    """

    obs_dim, act_dim = OBS_DIM, ACT_DIM

    def __init__(self, env_id=3, num_envs=16, seed=0, task="paper", maps=None, **overrides):
        if not (isinstance(task, str) and task in TASKS):
            raise ValueError(
                f"AmphibiousEnv: unknown task {task!r} (choose {' or '.join(map(repr, TASKS))})"
            )
        options, known = (
            dict(TASKS[task], **overrides),
            {f.name: type(f.default) for f in fields(EnvConfig)},
        )
        if unknown := set(options) - set(known):
            raise ValueError(
                f"AmphibiousEnv: unknown option(s) {sorted(unknown)} "
                f"(EnvConfig has {', '.join(known)})"
            )
        for name, value in dict(
            options, num_envs=num_envs
        ).items():  # a count takes no bool, 2.5 or '4'
            want, real = (
                known.get(name, int),
                is_int(value) or isinstance(value, (float, np.floating)),
            )
            if not (
                is_int(value) if want is int else real if want is float else isinstance(value, want)
            ):
                raise ValueError(
                    f"AmphibiousEnv: {name} must be a{'n' * (want is int)} {want.__name__}, "
                    f"got {value!r}"
                )
        c = self.cfg = EnvConfig(**options)
        for name, (test, rule) in RULES.items():  # RULES: name -> (test, the rule in words)
            value = num_envs if name == "num_envs" else getattr(c, name)
            if not test(value):
                raise ValueError(f"AmphibiousEnv: {name} must be {rule}, got {value!r}")
        if isinstance(seed, (list, tuple)) and not seed:
            raise ValueError("AmphibiousEnv: a population needs a seed per member, got []")
        self.members = len(seed) if isinstance(seed, (list, tuple)) else 1
        self.task, self.num_envs, self.env_id = task, int(num_envs) * self.members, env_id
        self.member = np.repeat(np.arange(self.members), int(num_envs))  # each env's member
        self.pool, self.fresh = (
            map_pool(env_id, maps, self.num_envs),
            maps == "fresh",
        )  # fresh: each env's own map
        self.map = self.pool[0] if maps is None else None  # the one map, if there is one
        self.stack = MapStack(self.pool)
        self.obs_layout = STATE + (
            (("goal_local", 2),) if c.goal_local else ()
        )  # env.obs_layout: optional
        self.max_steps, self.obs_dim = c.max_steps, sum(n for _, n in self.obs_layout)
        size, diagonal = (
            self.stack.size,
            np.linalg.norm(self.stack.size),
        )  # fixed scaling, no running statistics:
        self.obs_scale = np.concatenate(
            [size, [c.v_air] * 3, size, [diagonal], [c.lidar_range] * N_RAYS]
        )
        # ... into these ranges (a crash into the map's side may stop a hair, EPS, outside it).
        hair, v, local = 1e-6, max(c.v_air, c.v_ground), np.ones(self.obs_dim - OBS_DIM)
        low = (
            np.concatenate([[-hair] * 3, [-v] * 3, -size - hair, [0.0] * (1 + N_RAYS)])
            / self.obs_scale
        )
        high = (
            np.concatenate(
                [size + hair, [v] * 3, size + hair, [diagonal + hair], [c.lidar_range] * N_RAYS]
            )
            / self.obs_scale
        )
        self.obs_low, self.obs_high = (
            np.append(low, -local).astype(np.float32),
            np.append(high, local).astype(np.float32),
        )
        self.act_low, self.act_high = -np.ones(ACT_DIM, np.float32), np.ones(ACT_DIM, np.float32)
        self.reset(seed)

    # -- episode starts ----------------------------------------------------------------
    def _drawn(self, envs, draw):
        """Random values for envs (env indices, ascending): draw(rng, k) from each member's
        generator for its k envs among them, in env order; a member's stream runs as it would in
        an env of its own."""
        if self.members == 1:  # the lone env: its one stream (a draw of 0 values takes none)
            return draw(self.rngs[0], len(envs))
        members, counts = np.unique(self.member[envs], return_counts=True)
        parts = [draw(self.rngs[k], c) for k, c in zip(members, counts, strict=True)]
        return np.concatenate(parts) if parts else draw(self.rngs[0], 0)

    def _free_ground_points(self, centre, radius, which, envs):
        """Free ground points drawn uniformly in discs around centre (n, 3) on maps which (n,),
        for envs (n,) (radius 0 gives the centres)."""
        pts = centre.copy()
        todo = np.arange(len(pts)) if radius > 0 else []
        for _ in range(100):
            if len(todo) == 0:
                return pts
            r, ang = (
                radius * np.sqrt(self._drawn(envs[todo], lambda g, k: g.random(k))),
                self._drawn(envs[todo], lambda g, k: g.uniform(0, 2 * np.pi, k)),
            )
            cand = centre[todo] + np.stack([r * np.cos(ang), r * np.sin(ang), 0 * r], -1)
            ok = ~self.stack.occupied(cand, which[todo])
            pts[todo[ok]] = cand[ok]
            todo = todo[~ok]
        raise RuntimeError("AmphibiousEnv: no free start point found near %s" % (centre,))

    def _exploring_points(self, which, envs):
        """Exploring starts on maps which (n,): free points 1 m from any obstacle and 3 m from
        the goal, up to explore_range in front of a random cross-map wall, on the ground or (a
        share explore_air) 0.25-1.5 m above its height; without walls, anywhere on the ground."""
        m, n = self.stack, len(which)
        pts, todo, walls = np.empty((n, 3)), np.arange(n), m.wall_axis.shape[1]
        ring = 1.0 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 0]])
        for _ in range(200):
            if len(todo) == 0:
                return pts
            k, these = len(todo), envs[todo]
            cand = np.column_stack(
                [
                    self._drawn(these, lambda g, c: g.uniform(1, m.size[0] - 1, c)),
                    self._drawn(these, lambda g, c: g.uniform(1, m.size[1] - 1, c)),
                    np.zeros(k),
                ]
            )
            w, on = self._drawn(these, lambda g, c: g.integers(max(1, walls), size=c)), which[todo]
            gap = self._drawn(these, lambda g, c: g.uniform(1.0, self.cfg.explore_range, c))
            if walls:
                cand[np.arange(k), m.wall_axis[on, w]] = (
                    m.wall_near[on, w] - m.wall_sign[on, w] * gap
                )
                air = self._drawn(these, lambda g, c: g.random(c)) < self.cfg.explore_air
                cand[air, 2] = m.wall_height[on[air], w[air]] + self._drawn(
                    these[air], lambda g, c: g.uniform(0.25, 1.5, c)
                )
            ok = ~m.occupied(cand[:, None] + ring, on[:, None]).any(1) & (
                np.linalg.norm(cand - m.goal[on], axis=1) > 3.0
            )
            pts[todo[ok]] = cand[ok]
            todo = todo[~ok]
        raise RuntimeError("AmphibiousEnv: no free exploring start found")

    def _reset_envs(self, idx, draw=True):
        """New episodes in envs idx: each draws its map (from several, uniformly, unless
        draw=False; fresh: a new training map of the class), then its start and goal."""
        m = self.stack
        if self.fresh:
            for i in idx:
                self.pool[i] = make_map(
                    self.env_id, seed=int(self.rngs[self.member[i]].integers(*MAP_SEEDS["train"]))
                )
            m.replace(idx, [self.pool[i] for i in idx])  # only these envs' slots
        elif draw and len(self.pool) > 1:
            self.which[idx] = self._drawn(idx, lambda g, k: g.integers(len(self.pool), size=k))
        which = self.which[idx]
        start = self._free_ground_points(m.start[which], self.cfg.start_jitter, which, idx)
        if self.cfg.explore_starts > 0:
            explore = self._drawn(idx, lambda g, k: g.random(k)) < self.cfg.explore_starts
            if explore.any():
                start[explore] = self._exploring_points(which[explore], idx[explore])
        self.goal[idx] = self._free_ground_points(m.goal[which], self.cfg.goal_jitter, which, idx)
        self.pos[idx], self.vel[idx], self.prev_a[idx] = start, 0.0, 0.0
        to_goal = self.goal[idx] - start
        self.heading[idx] = np.arctan2(to_goal[:, 1], to_goal[:, 0])
        self.freeze[idx], self.sq_change[idx] = 0, 0.0
        self.D[idx] = np.linalg.norm(to_goal, axis=1)
        self.phi[idx] = traversal_potential(m.at(which), start, self.cfg)
        self.walls = m.at(self.which)  # each env's walls, for the reward
        for key in TOTALS:
            self.totals[key][idx] = 0.0

    def reset(self, seed=None):
        """Start every env's episode; a seed re-seeds the env's generator (a population: a list,
        a seed per member), else it carries on."""
        seeds = (
            [None] * self.members
            if seed is None
            else list(seed)
            if isinstance(seed, (list, tuple))
            else [seed]
        )
        ok = seed is None or all(is_int(s) and s >= 0 for s in seeds)
        if len(seeds) != self.members or not ok:
            rule = (
                "None or an integer >= 0"
                if self.members == 1
                else f"None or a list of {self.members} integers >= 0 (a seed per member)"
            )
            raise ValueError(f"AmphibiousEnv: seed must be {rule}, got {seed!r}")
        if seed is not None or not hasattr(self, "rngs"):
            self.rngs = [np.random.default_rng(s) for s in seeds]
        n = self.num_envs
        self.pos, self.vel, self.prev_a, self.goal = (np.zeros((n, 3)) for _ in range(4))
        self.heading, self.D, self.phi, self.sq_change = (np.zeros(n) for _ in range(4))
        self.freeze, self.totals = np.zeros(n, int), {key: np.zeros(n) for key in TOTALS}
        per = n // self.members  # env i of each member on pool[i mod K]; fresh: its own map
        self.which = (
            np.arange(n) if self.fresh else np.tile(np.arange(per) % len(self.pool), self.members)
        )
        self._reset_envs(np.arange(n), draw=False)
        return self._observe(), self._info(np.zeros(n, bool))

    # -- sensing (§4.1.1) --------------------------------------------------------------
    def lidar(self, pos, heading, which=0):
        """The N_RAYS ray distances from each position (on maps which), in the heading frame."""
        ang = heading[:, None] + LIDAR_ANGLES[:, 0]
        dirs = np.stack(
            [
                LIDAR_COS_EL * np.cos(ang),
                LIDAR_COS_EL * np.sin(ang),
                np.broadcast_to(LIDAR_SIN_EL, ang.shape),
            ],
            -1,
        )
        return self.stack.raycast(
            pos[:, None, :], dirs, self.cfg.lidar_range, np.asarray(which)[..., None]
        )

    def _observe(self, pos=None, vel=None, goal=None, heading=None, which=None):
        """The OBS_DIM scaled numbers of §4.1.1 (STATE) for the given states (default: the
        current), and with goal_local the 2 clipped numbers of the goal's x, y offset after them."""
        if pos is None:
            pos, vel, goal, heading = self.pos, self.vel, self.goal, self.heading
        delta = goal - pos  # Eq. 8
        D = np.sqrt((delta * delta).sum(1, keepdims=True))  # Eq. 9
        obs = (
            np.hstack(
                [
                    pos,
                    vel,
                    delta,
                    D,
                    self.lidar(pos, heading, self.which if which is None else which),
                ]
            )
            / self.obs_scale
        )
        if self.cfg.goal_local:  # not the paper's: the last metres to the goal, resolved
            obs = np.hstack([obs, np.clip(delta[:, :2] / self.cfg.goal_local, -1.0, 1.0)])
        return obs.astype(np.float32)

    # -- dynamics and reward (§2, §4.1.3) ----------------------------------------------
    def step(self, actions):
        c, m, n = self.cfg, self.stack, self.num_envs
        a = np.asarray(actions, dtype=float)
        if a.shape != (n, ACT_DIM):
            raise ValueError(f"AmphibiousEnv.step: actions must have shape ({n}, 3), got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(1))
            raise ValueError(
                "AmphibiousEnv.step: actions contain NaN or infinite values "
                f"(envs {bad[:8].tolist()})"
            )
        a = clip_actions(a)
        p0 = self.pos
        flying0 = p0[:, 2] > c.flight_z
        speed = np.where(flying0, c.v_air, c.v_ground) * (
            self.freeze == 0
        )  # §2.1: frozen while folding
        p1 = p0 + a * speed[:, None] * c.dt  # v = a * v_max(mode)
        p1[:, 2] = np.maximum(p1[:, 2], 0.0)  # the floor clamps z >= 0
        seg, length = p1 - p0, np.linalg.norm(p1 - p0, axis=1)
        # Swept collision check: the first hit on the segment travelled this step.
        go = length > 1e-12
        dirs = np.where(go[:, None], seg, [1.0, 0.0, 0.0])
        hit = m.raycast(p0, dirs, np.where(go, length, 0.0), self.which)
        collided = go & (hit < length - 1e-9)
        if collided.any():
            p1[collided] = (
                p0[collided] + dirs[collided] / length[collided, None] * hit[collided, None]
            )
            length = np.where(collided, hit, length)
        energy, _, flight_seg = segment_energy(p0, p1, c.c_ground, c.c_air, c.flight_z)  # Eq. 1
        switched = (p1[:, 2] > c.flight_z) != flying0
        self.freeze = np.where(
            switched, int(round(c.freeze_s / c.dt)), np.maximum(self.freeze - 1, 0)
        )
        horiz = np.hypot(seg[:, 0], seg[:, 1]) > 1e-9  # a vertical step keeps the heading
        self.heading = np.where(horiz, np.arctan2(seg[:, 1], seg[:, 0]), self.heading)
        self.pos, self.vel = p1, (p1 - p0) / c.dt
        D = np.linalg.norm(self.goal - p1, axis=1)
        success = ~collided & (D <= c.goal_radius)
        r, self.phi, _ = reward(
            c, self.walls, p1, self.D, D, collided, success, a, self.prev_a, self.phi, energy
        )
        self.sq_change += ((a - self.prev_a) ** 2).sum(1)
        self.D, self.prev_a = D, a
        t, flown = self.totals, np.where(flight_seg, length, 0.0)
        for key, add in zip(
            TOTALS,
            (1, r, length, flown, np.where(flight_seg, 0.0, length), energy, switched),
            strict=False,
        ):
            t[key] += add
        t["smoothness"] = self.sq_change / t["steps"]  # mean ||a_t - a_{t-1}||^2
        terminated = success | collided
        truncated = ~terminated & (t["steps"] >= c.max_steps)
        done = terminated | truncated
        final = {k: np.where(done, v, np.nan) for k, v in t.items()}  # NaN: still running
        final.update(
            success=success,
            collision=collided,
            truncated=truncated,
            position=np.where(done[:, None], p1, np.nan),
        )
        idx, state = (
            np.flatnonzero(done),
            lambda: (self.pos, self.vel, self.goal, self.heading, self.which),
        )
        if (
            len(idx) and not self.fresh
        ):  # same-step autoreset: one LiDAR cast for the new and the final states
            last = [v[idx] for v in state()]
            self._reset_envs(idx)
            both = self._observe(
                *(np.concatenate([v, w]) for v, w in zip(state(), last, strict=True))
            )
            obs, final_obs = both[:n], both[:n].copy()
            final_obs[idx] = both[n:]
        else:
            # (fresh: the finished episodes' maps leave the stack at the reset, so cast before it)
            final_obs = self._observe()
            obs = final_obs.copy()
            if len(idx):
                self._reset_envs(idx)
                obs[idx] = self._observe(*(v[idx] for v in state()))
        return (
            obs,
            r,
            terminated,
            truncated,
            dict(self._info(done), final=final, final_obs=final_obs),
        )

    def _info(self, done):
        return {
            "done": done,
            "totals": {k: v.copy() for k, v in self.totals.items()},
            "position": self.pos.copy(),
        }


# -- the command line: the benchmark -----------------------------------------------------
def _bench():
    print("env steps per second, random actions, Env 3 (one core):")
    for n, maps, k in (
        (1, None, 1),
        (16, None, 1),
        (256, None, 1),
        (16, 16, 1),
        (16, "fresh", 1),
        (16, None, 8),
        (16, "fresh", 8),
    ):
        seed = list(range(k)) if k > 1 else 0  # k > 1: a population of k members of n envs
        env = AmphibiousEnv(3, num_envs=n, seed=seed, maps=maps)
        n, acts = env.num_envs, np.random.default_rng(0).uniform(-1, 1, (64, env.num_envs, 3))
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < 3.0:
            env.step(acts[steps % 64])
            steps += 1
        where = {None: "one map", 16: "16 maps", "fresh": "a new map every episode"}[maps]
        who = f"{k} x {n // k}" if k > 1 else f"{n:4d}"
        print(
            f"  {who:>6} envs, {where:23s}: {steps * n / (time.perf_counter() - t0):10,.0f} "
            "env-steps/s"
        )
    t0 = time.perf_counter()
    for k in range(20):
        make_map(3, seed=MAP_SEEDS["train"][0] + k)
    print(f"map generation, Env 3's class: {(time.perf_counter() - t0) / 20 * 1000:.0f} ms per map")
    print("the planner's time: python planner.py")


def main(argv=None):
    p = argparse.ArgumentParser(
        description="The land-air amphibious environment: its benchmark "
        "(pictures: python -m experiments map)."
    )
    p.add_argument(
        "--bench",
        action="store_true",
        help="measure env steps/s (1, 16, 256 envs; 16 maps; fresh maps; a population of 8 x 16) "
        "and map generation",
    )
    _bench() if p.parse_args(argv).bench else p.print_help()


if __name__ == "__main__":
    main()
