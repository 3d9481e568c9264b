"""The energy-optimal planner (beyond the paper): the lowest-energy collision-free path
on any map of env.py among the paths of a voxel lattice (26 neighbours, 0.5 m by default):
the lattice optimum (Table 4's "optimal planner", and each evaluation episode's energy
ratio). It is not a strict lower bound: a straight segment between the lattice's 26
directions is up to 8 % shorter than its lattice path in a plane, 11 % in space, so a path
off the lattice can be cheaper (and at 0.5 m narrow gaps are missed). Eq. 1 is the cost;
`python planner.py` plans Env 1-3 and times it.
"""

import argparse
import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from env import EnvConfig, Map, make_map, segment_energy

# == The lattice: free points, and edges that no obstacle cuts ==========================
# Half of the 26 neighbour offsets; each edge is relaxed in both directions.
OFFSETS = [
    (i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)
]


def _shift(o, shape):
    """Slices (src, dst) so that dst node = src node + o on a lattice of this shape."""
    src = tuple(slice(max(0, -k), n - max(0, k)) for k, n in zip(o, shape, strict=True))
    dst = tuple(slice(max(0, k), n - max(0, -k)) for k, n in zip(o, shape, strict=True))
    return src, dst


def _lattice(m, res, ground_only, cfg):
    """The planner's lattice on map m: its points (nx, ny, nz, 3), which are free, the edges
    [(offset, src, dst, cost)]."""
    tops = np.concatenate([m.boxes[:, 5], m.cylinders[:, 4], [0.0]])
    nx, ny = (int(round(s / res)) + 1 for s in m.size[:2])
    shape = (nx, ny, 1 if ground_only else min(int(m.size[2] / res) + 1, int(tops.max() / res) + 2))
    grid = np.stack(np.meshgrid(*(np.arange(k) * res for k in shape), indexing="ij"), -1)
    free = ~m.occupied(grid)
    margin = 1.01 * res * math.sqrt(3)  # the longest edge
    grown = Map(
        m.boxes + np.repeat([-margin, margin], 3),
        m.cylinders + np.array([0, 0, margin, -margin, margin]),
        size=m.size,
    )
    near = grown.occupied(grid)  # edges here need a ray test
    edges = []
    for o in OFFSETS:
        if ground_only and o[2] != 0:
            continue
        src, dst = _shift(o, shape)
        ok = free[src] & free[dst]
        test = ok & (near[src] | near[dst])
        length = res * math.sqrt(sum(k * k for k in o))
        if test.any():  # in chunks of about 8192 rays
            p = grid[src][test]
            ok[test] = ~np.concatenate(
                [
                    m.raycast(q, np.broadcast_to(o, q.shape), length) < length - 1e-9
                    for q in np.array_split(p, -(-len(p) // 8192))
                ]
            )
        flying = (grid[src][..., 2] > cfg.flight_z) | (grid[dst][..., 2] > cfg.flight_z)
        cost = np.where(ok, length * np.where(flying, cfg.c_air, cfg.c_ground), np.inf).astype(
            np.float32
        )
        edges.append((o, src, dst, cost))
    return grid, free, edges


def _distances(shape, edges, source):
    """Each lattice point's least energy from source, J (inf: unreachable), by vectorised
    Bellman-Ford relaxation until nothing changes; float32: a path is chosen with it, its energy
    summed in float64."""
    dist = np.full(shape, np.inf, np.float32)
    dist[source] = 0.0
    while True:
        before = dist.copy()
        for _o, src, dst, cost in edges:
            np.minimum(dist[dst], dist[src] + cost, out=dist[dst])
            np.minimum(dist[src], dist[dst] + cost, out=dist[src])
        if np.array_equal(before, dist):
            return dist


def cost_to_go(m, resolution=0.5, goal=None, cfg=None):
    """The least energy (J) from every lattice point of map m to goal (default: the map's), the
    field C*(p) on the lattice of plan_energy_optimal (an edge costs the same both ways, so the
    distances from the goal are the costs to it); a point p of space reads it at
    round(p / resolution). Returns the (nx, ny, nz) array, inf where no path exists (inside an
    obstacle, above the lattice's top)."""
    res, cfg = _resolution(resolution), cfg or EnvConfig()
    grid, free, edges = _kept_lattice(m, res, False, cfg)
    return _distances(free.shape, edges, _node(m.goal if goal is None else goal, res, free))


def _resolution(resolution):
    number = isinstance(resolution, (int, float, np.integer, np.floating)) and not isinstance(
        resolution, bool
    )
    res = float(resolution) if number else math.nan
    if not (math.isfinite(res) and res > 0):
        raise ValueError(
            "plan_energy_optimal: resolution must be a finite number > 0 (metres), "
            f"got {resolution!r}"
        )
    return res


def _kept_lattice(m, res, ground_only, cfg):
    """_lattice, built once per map and kept on it (a map is not changed after it is made)."""
    key = (res, bool(ground_only), cfg.flight_z, cfg.c_ground, cfg.c_air)
    if key not in m._lattices:
        m._lattices[key] = _lattice(m, res, ground_only, cfg)
    return m._lattices[key]


def _ijk(p, res):
    """The indices of the lattice point nearest p."""
    return tuple(int(round(v / res)) for v in p)


def _node(p, res, free):
    """The lattice point nearest p, which must be free."""
    ijk = _ijk(p, res)
    if not all(0 <= i < n for i, n in zip(ijk, free.shape, strict=True)) or not free[ijk]:
        raise ValueError(f"plan_energy_optimal: {tuple(p)} is not a free lattice point")
    return ijk


def plan_energy_optimal(m, resolution=0.5, start=None, goal=None, ground_only=False, cfg=None):
    """The lowest-energy collision-free path from start to goal (default: the map's; each
    rounded to the nearest lattice point) on a lattice of this resolution: 26 neighbours,
    each edge costing its length times C_air if either end flies, else C_ground (Eq. 1);
    levels up to just above the tallest obstacle (higher only adds length); Dijkstra's
    distances by vectorised Bellman-Ford relaxation until nothing changes. The lattice is
    built once per map and kept on it (a map is not changed after it is made).
    Returns dict(path (k, 3) or None, energy_J, length, flight_length, ground_length)."""
    res, cfg = _resolution(resolution), cfg or EnvConfig()
    grid, free, edges = _kept_lattice(m, res, ground_only, cfg)
    shape = free.shape
    s, g = (
        _node(p, res, free)
        for p in (m.start if start is None else start, m.goal if goal is None else goal)
    )
    dist = _distances(shape, edges, s)
    if not np.isfinite(dist[g]):
        return dict(
            path=None, energy_J=np.inf, length=np.inf, flight_length=np.inf, ground_length=np.inf
        )
    path = [g]
    while path[-1] != s:  # walk back to the neighbour u of least dist[u] + cost(u, v)
        v, best = path[-1], (np.inf, None)
        for o, src, _dst, cost in edges:
            for sign in (1, -1):
                u = tuple(a - sign * k for a, k in zip(v, o, strict=True))
                lo = u if sign == 1 else v  # cost is stored at the edge's lower end
                if all(0 <= i < n for i, n in zip(u, shape, strict=True)):
                    best = min(
                        best,
                        (
                            dist[u]
                            + cost[tuple(i - sl.start for i, sl in zip(lo, src, strict=True))],
                            u,
                        ),
                        key=lambda t: t[0],
                    )
        path.append(best[1])
    pts = np.array(path[::-1], float) * res
    energy, seg_len, flying = segment_energy(
        pts[:-1], pts[1:], cfg.c_ground, cfg.c_air, cfg.flight_z
    )
    return dict(
        path=pts,
        energy_J=float(energy.sum()),
        length=float(seg_len.sum()),
        flight_length=float(seg_len[flying].sum()),
        ground_length=float(seg_len[~flying].sum()),
    )


# == Optima kept between runs ==============================================================
# Every run of a grid evaluates the same episodes of a map (one evaluation seed), so their optima
# are the same: reproduce.sh keeps them in $IPPO_OPTIMA_CACHE, planned once for all runs.
CODE = hashlib.sha256(
    b"".join((Path(__file__).parent / f).read_bytes() for f in ("planner.py", "env.py"))
).digest()  # what the optima depend on besides their inputs


def optimum_energy(m, resolution, start, goal, cfg=None, cache=None):
    """plan_energy_optimal(m, resolution, start, goal, cfg=cfg)["energy_J"], kept in the folder
    cache (None: os.environ["IPPO_OPTIMA_CACHE"] if set, else not kept) under a key of all it
    depends on: the map's obstacles and size, the resolution, the lattice points of start and
    goal, the energy model's constants and the code of planner.py and env.py. A value kept there
    is read back, never planned again: the same number, from a file that is written whole."""
    cache = cache or os.environ.get("IPPO_OPTIMA_CACHE") or None
    if cache is None:
        return plan_energy_optimal(m, resolution, start, goal, cfg=cfg)["energy_J"]
    res, cfg = _resolution(resolution), cfg or EnvConfig()
    key = hashlib.sha256(CODE)
    for a in (m.boxes, m.cylinders, m.size):
        key.update(np.ascontiguousarray(a, np.float64).tobytes())
    nodes = [_ijk(start, res), _ijk(goal, res)]  # what plan_energy_optimal plans between
    key.update(json.dumps([res, nodes, cfg.flight_z, cfg.c_ground, cfg.c_air]).encode())
    path = Path(cache) / f"{key.hexdigest()[:40]}.json"
    if path.is_file():
        return json.loads(path.read_text())["energy_J"]
    energy = plan_energy_optimal(m, res, start, goal, cfg=cfg)["energy_J"]
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(f".{path.name}.{os.getpid()}")  # written whole, then renamed
    part.write_text(json.dumps(dict(energy_J=energy)))
    part.replace(path)
    return energy


# == The command line: the paper maps' optima and the planner's time ======================
def main(argv=None):
    p = argparse.ArgumentParser(
        description="The energy-optimal planner on Env 1-3's paper maps (or an unseen map)."
    )
    p.add_argument(
        "--env",
        type=int,
        nargs="+",
        choices=(1, 2, 3),
        default=[1, 2, 3],
        help="maps [default 1 2 3]",
    )
    p.add_argument(
        "--map-seed",
        type=int,
        default=None,
        help="an unseen map of each class instead of its paper map",
    )
    p.add_argument("--resolution", type=float, default=0.5, help="lattice spacing, m [default 0.5]")
    args = p.parse_args(argv)
    if not (
        math.isfinite(args.resolution) and args.resolution > 0
    ):  # one line, as argparse reports bad input
        raise SystemExit(
            "planner.py: error: --resolution must be a finite number > 0 (metres), "
            f"got {args.resolution:g}"
        )
    if args.map_seed is not None and args.map_seed < 0:
        raise SystemExit(
            f"planner.py: error: --map-seed must be an integer >= 0, got {args.map_seed}"
        )
    for env_id in args.env:
        m, t0 = make_map(env_id, seed=args.map_seed), time.perf_counter()
        plan = plan_energy_optimal(m, args.resolution)
        print(
            f"{m.name} at {args.resolution:g} m: {plan['energy_J'] / 1000:.2f} kJ, path "
            f"{plan['length']:.1f} m (flight {plan['flight_length']:.1f} m), planned in "
            f"{time.perf_counter() - t0:.2f} s"
        )


if __name__ == "__main__":
    main()
