"""Tests of env.py, each an executable example with numbers: ray casting and the LiDAR,
the robot's speeds, collisions and energy, the reward term by term, autoreset and seeding, the
tasks and the observation's range, the Gymnasium and Stable-Baselines3 adapters
(gymnasium_env.py), the paper maps, several maps in one vector of envs, and the lattice planner
(planner.py). `FAST=1 python -m pytest -q` leaves out the end-to-end runs (conftest.py).
"""

import dataclasses
import hashlib
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import env
import ippo
from env import AmphibiousEnv, Map, make_map
from planner import plan_energy_optimal

HERE = Path(__file__).resolve().parent


BOX = [10, 10, 0, 12, 12, 3]  # a 2 x 2 x 3 m box
CYL = [20, 20, 1.0, 0, 2]  # a cylinder of radius 1 m, 2 m tall
TINY_MAP = Map(boxes=[BOX], cylinders=[CYL])


def cast(origin, direction, max_range=50.0, m=TINY_MAP):
    return float(m.raycast(np.array([origin], float), np.array([direction], float), max_range)[0])


@pytest.mark.parametrize(
    "origin, direction, expected",
    [
        ((5, 11, 1), (1, 0, 0), 5.0),  # box face
        ((11, 15, 1), (0, -1, 0), 3.0),  # box face from the other side
        ((15, 20, 1), (1, 0, 0), 4.0),  # cylinder side, head on
        ((17, 17, 1), (1, 1, 0), 3 * math.sqrt(2) - 1.0),  # cylinder side, diagonal
        ((20, 20, 5), (0, 0, -1), 3.0),  # cylinder top (cap)
        ((18, 20, 4), (1, 0, -1), 2 * math.sqrt(2)),  # cylinder cap, oblique
        ((45, 30, 1), (1, 0, 0), 5.0),  # side boundary x = 50
        ((30, 3, 1), (0, -1, 0), 3.0),  # side boundary y = 0
        ((30, 30, 15), (0, 0, 1), 5.0),  # ceiling
        ((30, 30, 1), (0, 0, -1), 50.0),  # the floor reads free (max range)
        ((30, 30, 1), (1, 0, -1), 50.0),  # ... also at a slant
        ((10, 5, 1), (0, 1, 0), 5.0),  # axis-parallel, in the face plane
        ((9.99, 5, 1), (0, 1, 0), 45.0),  # ... just outside it: boundary
        ((11, 11, 1), (1, 0, 0), 0.0),  # starting inside a box
        ((20.5, 20, 1), (0, 0, 1), 0.0),  # starting inside a cylinder
        ((5, 11, 1), (-1, 0, 0), 5.0),  # away from the box: boundary
    ],
)
def test_raycast_against_hand_computed_distances(origin, direction, expected):
    assert cast(origin, direction) == pytest.approx(expected, abs=1e-9)


def test_raycast_caps_at_max_range_and_floor_beyond_obstacle():
    assert cast((5, 11, 1), (1, 0, 0), max_range=4.0) == 4.0
    # A downward slant that meets the floor (at 1.41 m) before the box (5 m away) is free.
    assert cast((5, 11, 1), (1, 0, -1), max_range=10.0) == 10.0


def test_raycast_agrees_with_ray_marching_on_env3():
    """Exact intersections against a brute-force march in 1 mm steps on a paper map."""
    m = make_map(3)
    rng = np.random.default_rng(1)
    n = 300
    o = np.column_stack(
        [rng.uniform(0, 50, n), rng.uniform(0, 50, n), rng.choice([0.0, 0.7, 1.6, 3.0], n)]
    )
    d = rng.normal(size=(n, 3))
    d[::7, 2] = 0.0  # horizontal rays
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ts = np.linspace(0, 10, 10001)
    pts = o[:, None] + ts[None, :, None] * d[:, None]
    occ, below = m.occupied(pts), pts[..., 2] < 0
    march = np.array(
        [
            10.0
            if below[i].any() and (not occ[i].any() or below[i].argmax() < occ[i].argmax())
            else (ts[occ[i].argmax()] if occ[i].any() else 10.0)
            for i in range(n)
        ]
    )
    got = m.raycast(o, d, 10.0)
    assert (got < 10).sum() > 50  # many rays hit something
    np.testing.assert_allclose(got, march, atol=1.01e-3)


def test_raycast_of_rays_grouped_by_origin_equals_the_same_rays_one_by_one():
    """origins (N, 1, 3) with directions (N, R, 3), the LiDAR's call, take the grouped path of
    raycast; each ray cast alone (N * R origins) reads the same distance
    (R = 5 here: any number of rays per origin)."""
    m = make_map(3)
    rng = np.random.default_rng(2)
    pos = np.column_stack([rng.uniform(0, 50, 64), rng.uniform(0, 50, 64), rng.uniform(0, 3, 64)])
    dirs = rng.normal(size=(64, 5, 3))
    grouped = m.raycast(pos[:, None], dirs, 10.0)
    flat = m.raycast(np.repeat(pos, 5, 0), dirs.reshape(-1, 3), 10.0).reshape(64, 5)
    assert (grouped < 10).sum() > 20  # many rays hit something
    np.testing.assert_array_equal(grouped, flat)


def parts(layout):
    """Each part of an observation layout (env.STATE, an env's obs_layout) as its slice of
    the observation."""
    ends = np.cumsum([n for _, n in layout])
    return {
        name: slice(int(end - n), int(end)) for (name, n), end in zip(layout, ends, strict=True)
    }


RAYS = [
    tuple(a) for a in np.degrees(env.LIDAR_ANGLES).round().astype(int).tolist()
]  # (azimuth, elevation) in degrees


def ray(azimuth, elevation=0):
    """The LiDAR ray at (azimuth, elevation) degrees in the heading frame: its index in the
    observation's rays."""
    return RAYS.index((azimuth, elevation))


def test_the_papers_state_is_21_numbers_with_11_lidar_rays():
    """§4.1.1: position 3, velocity 3, goal (dx, dy, dz, D) 4 and 11 LiDAR distances, 21 inputs,
    the rays in the order of env.py's comment. The one test of the paper's ray count: the others
    read the layout (env.STATE, obs_layout), so another LIDAR_ANGLES changes this test
    (and the committed policies, trained on 21 inputs)."""
    assert (
        env.STATE == (("position", 3), ("velocity", 3), ("goal", 4), ("lidar", 11))
        and env.OBS_DIM == 21
    )
    assert parts(env.STATE) == {
        "position": slice(0, 3),
        "velocity": slice(3, 6),
        "goal": slice(6, 10),
        "lidar": slice(10, 21),
    }
    assert RAYS == [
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
    assert AmphibiousEnv(3, num_envs=1).obs_layout == env.STATE and env.N_RAYS == 11


# What each ray reads from (25, 25, 5) m with one wall 3 m away (the walls span the map, nothing
# else lies within the 10 m range, and the floor reads free): 3 m over the cosine of the angle
# between the ray and the wall's normal, i.e. 3 head on, 3 / cos 45 = 3 sqrt 2 = 4.24 at 45 degrees,
# 3 / (cos 45 cos 45) = 6 for a ray 45 degrees to the side and 45 up or down against a wall ahead or
# beside it; 10 (the range) for a ray parallel to the wall or away.
S2, FREE = 3 * math.sqrt(2), 10.0
SEES = {  # (azimuth, elevation): (wall ahead, on the left, on the right, above, below)
    (0, 0): (3, FREE, FREE, FREE, FREE),
    (90, 0): (FREE, 3, FREE, FREE, FREE),
    (-90, 0): (FREE, FREE, 3, FREE, FREE),
    (45, 0): (S2, S2, FREE, FREE, FREE),
    (-45, 0): (S2, FREE, S2, FREE, FREE),
    (0, 45): (S2, FREE, FREE, S2, FREE),
    (0, -45): (S2, FREE, FREE, FREE, S2),
    (45, 45): (6, 6, FREE, S2, FREE),
    (-45, 45): (6, FREE, 6, S2, FREE),
    (45, -45): (6, 6, FREE, FREE, S2),
    (-45, -45): (6, FREE, 6, FREE, S2),
}
WALLS = {  # heading: the boxes 3 m ahead, left, right, above and below (25, 25, 5)
    0.0: (
        [28, 0, 0, 29, 50, 20],
        [0, 28, 0, 50, 29, 20],
        [0, 21, 0, 50, 22, 20],
        [0, 0, 8, 50, 50, 9],
        [0, 0, 1, 50, 50, 2],
    ),
    90.0: (
        [0, 28, 0, 50, 29, 20],
        [21, 0, 0, 22, 50, 20],
        [28, 0, 0, 29, 50, 20],
        [0, 0, 8, 50, 50, 9],
        [0, 0, 1, 50, 50, 2],
    ),
}


@pytest.mark.parametrize("heading", WALLS)
def test_each_lidar_ray_reads_a_wall_3_m_away_at_its_hand_computed_distance(heading):
    """Facing +x (heading 0) and +y (90 degrees; the left is then -x): one wall at a time ahead,
    left, right, above or below, each ray against SEES, so a ray pointing anywhere but its (azimuth,
    elevation) in the heading frame reads a wrong number in one of the five."""
    for k, (side, box) in enumerate(
        zip(("ahead", "left", "right", "above", "below"), WALLS[heading], strict=True)
    ):
        e = AmphibiousEnv(Map(boxes=[box]), num_envs=1)
        got = e.lidar(np.array([[25.0, 25, 5]]), np.radians([heading]))[0]
        np.testing.assert_allclose(
            got, [SEES[r][k] for r in RAYS], atol=1e-9, err_msg=f"the wall {side}; rays {RAYS}"
        )


def test_lidar_is_in_the_heading_frame():
    """A box 3 m ahead reads 3 on the front ray; after turning to +y it is on the right."""
    m = Map(boxes=[[13, 9, 0, 14, 11, 5]], start=(10, 10, 0), goal=(40, 10, 0))
    e = AmphibiousEnv(m, num_envs=1)
    obs, _ = e.reset()
    lidar = obs[0, parts(e.obs_layout)["lidar"]] * 10.0
    assert lidar[ray(0)] == pytest.approx(3.0, abs=1e-6)  # front
    assert lidar[ray(90)] == pytest.approx(10.0) and lidar[ray(-90)] == pytest.approx(10.0)
    obs, *_ = e.step(np.array([[0.0, 1.0, 0.0]]))  # drive 1 m toward +y
    lidar = obs[0, parts(e.obs_layout)["lidar"]] * 10.0
    assert lidar[ray(-90)] == pytest.approx(3.0, abs=1e-6)  # the box is now right
    assert lidar[ray(0)] == pytest.approx(10.0)


def test_map_occupancy_is_closed_and_bounded():
    pts = [
        (11, 11, 1),
        (12, 12, 3),
        (12.01, 11, 1),
        (20, 20.999, 2),
        (25, 25, 0),
        (-0.1, 5, 1),
        (5, 5, 20.1),
    ]
    assert TINY_MAP.occupied(np.array(pts)).tolist() == [True, True, False, True, False, True, True]


# -- the robot: speeds, collisions, energy, freeze --------------------------------------
OPEN = Map(start=(5, 25, 0), goal=(45, 25, 0))


def drive(e, action, steps):
    out = []
    for _ in range(steps):
        out.append(e.step(np.tile(action, (e.num_envs, 1))))
    return out


def test_ground_and_flight_energy_for_10_m():
    e = AmphibiousEnv(OPEN, num_envs=1)
    *_, (obs, r, term, trunc, info) = drive(e, [1.0, 0, 0], 10)  # 10 m at 1 m/s
    assert info["totals"]["ground_length"][0] == pytest.approx(10.0)
    assert info["totals"]["energy_J"][0] == pytest.approx(464.0)
    air = AmphibiousEnv(Map(start=(5, 25, 3), goal=(45, 25, 0)), num_envs=1)
    *_, (obs, r, term, trunc, info) = drive(air, [1.0, 0, 0], 5)  # 10 m at 2 m/s
    assert info["position"][0].tolist() == pytest.approx([15, 25, 3])
    assert info["totals"]["flight_length"][0] == pytest.approx(10.0)
    assert info["totals"]["energy_J"][0] == pytest.approx(2703.0)


def test_two_metre_flight_step_into_a_thin_wall_collides():
    wall = Map(boxes=[[10, 0, 0, 10.5, 50, 5]], walls=[0], start=(9.0, 25, 3), goal=(40, 25, 0))
    e = AmphibiousEnv(wall, num_envs=1)
    obs, r, term, trunc, info = e.step(np.array([[1.0, 0, 0]]))  # 9.0 -> 11.0 crosses the wall
    assert term[0] and info["final"]["collision"][0] and not info["final"]["success"][0]
    assert info["final"]["position"][0].tolist() == pytest.approx(
        [10.0, 25, 3]
    )  # stopped at the face
    assert info["final"]["path_length"][0] == pytest.approx(1.0)
    assert r[0] < -100 + 5  # the collision penalty
    assert info["position"][0].tolist() == pytest.approx([9.0, 25, 3])  # autoreset to the start


def test_a_collision_within_the_goal_radius_is_a_crash_not_a_success():
    """A thin wall 0.5 m before the goal: the step that hits it ends 0.5 m from the goal, inside the
    1 m radius, and is a collision (-100, terminated) without the goal's 800."""
    m = Map(boxes=[[44.5, 24, 0, 44.8, 26, 3]], start=(43.7, 25, 0), goal=(45, 25, 0))
    e = AmphibiousEnv(m, num_envs=1)
    _, r, term, _, info = e.step(np.array([[1.0, 0, 0]]))
    assert term[0] and info["final"]["collision"][0] and not info["final"]["success"][0]
    assert info["final"]["position"][0, 0] == pytest.approx(44.5)
    assert r[0] == pytest.approx(
        (1.3 - 0.5) - 100 - 0.1 - 0.1 * 1.0, abs=1e-6
    )  # Eq. 10, 12, 13, 14


def test_leaving_the_map_is_a_collision():
    e = AmphibiousEnv(Map(start=(0.5, 25, 0), goal=(45, 25, 0)), num_envs=1)
    _, r, term, _, info = e.step(np.array([[-1.0, 0, 0]]))
    assert term[0] and info["final"]["collision"][0]


def test_mode_change_freezes_the_robot_for_two_seconds():
    e = AmphibiousEnv(OPEN, num_envs=1)
    _, _, _, _, info = e.step(np.array([[0, 0, 1.0]]))  # take off: z 0 -> 1 m
    assert info["position"][0, 2] == pytest.approx(1.0)
    assert info["totals"]["mode_switches"][0] == 1
    for _ in range(2):  # 2 s of folding tracks
        _, _, _, _, info = e.step(np.array([[1.0, 0, 0]]))
        assert info["position"][0].tolist() == pytest.approx([5, 25, 1.0])
    _, _, _, _, info = e.step(np.array([[1.0, 0, 0]]))  # now it flies at 2 m/s
    assert info["position"][0].tolist() == pytest.approx([7, 25, 1.0])
    free = AmphibiousEnv(OPEN, num_envs=1, freeze_s=0.0)
    free.step(np.array([[0, 0, 1.0]]))
    _, _, _, _, info = free.step(np.array([[1.0, 0, 0]]))
    assert info["position"][0].tolist() == pytest.approx([7, 25, 1.0])


def test_actions_are_clipped_into_the_unit_ball_and_nan_is_refused():
    e = AmphibiousEnv(OPEN, num_envs=2)
    _, _, _, _, info = e.step(np.array([[5.0, 0, 0], [1.0, 1.0, 0]]))
    step = info["position"] - np.array([[5, 25, 0], [5, 25, 0]])
    assert step[0].tolist() == pytest.approx([1, 0, 0])  # clipped to 1
    assert np.linalg.norm(step[1]) == pytest.approx(1.0)  # (1, 1) scaled to norm 1
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="NaN or infinite"):
            e.step(np.array([[bad, 0, 0], [0, 0, 0]]))
    with pytest.raises(ValueError, match="shape"):
        e.step(np.zeros((3, 3)))


# -- the reward, term by term ------------------------------------------------------------
def test_each_reward_term_against_a_hand_computation():
    """env.reward for two robots on a map with a 1.5 m wall at x = 20 (h_obs = 2 m): one at (10, 25,
    0.1), 10 m before the wall, that got 1 m closer to the goal and crashed; one at (16, 25, 2.2), 4
    m before it (L_obstacle = 1), at the goal, having turned from +y to +x."""
    m = Map(boxes=[[20, 0, 0, 20.5, 50, 1.5]], walls=[0], start=(5, 25, 0), goal=(45, 25, 0))
    cfg = env.EnvConfig()
    pos, a, a_prev = (
        np.array([[10.0, 25, 0.1], [16.0, 25, 2.2]]),
        np.array([[0, 1.0, 0], [1.0, 0, 0]]),
        np.array([[0, 1.0, 0], [0, 1.0, 0]]),
    )
    args = (
        m,
        pos,
        np.array([10.0, 3.0]),
        np.array([9.0, 0.5]),
        np.array([True, False]),
        np.array([False, True]),
        a,
        a_prev,
    )
    bell = math.exp(-(0.2**2) / 0.5)  # at 2.2 m, 0.2 m above h_obs
    energy = np.array([46.4, 540.6])  # J: 1 m driven, 2 m flown
    total, phi, terms = env.reward(cfg, *args, np.array([0.0, 50.0]), energy)
    assert terms["distance"].tolist() == [1.0, 2.5]  # Eq. 10
    assert terms["altitude"] == pytest.approx([0.0, -10.0])  # Eq. 11: 5 x (2.2 - 0.2)
    assert terms["collision"].tolist() == [-100.0, 0.0]  # Eq. 12
    assert terms["time"].tolist() == [-0.1, -0.1]  # Eq. 13
    assert terms["smooth"] == pytest.approx([0.0, -0.2])  # Eq. 14: 0.1 x |(1, -1, 0)|^2
    assert terms["traversal"] == pytest.approx(
        [0.0, 50 * bell]
    )  # Eq. 15 as written (the paper task)
    assert terms["terminal"].tolist() == [0.0, 800.0]  # Eq. 16
    assert terms["energy"].tolist() == [0.0, 0.0]  # the paper's reward has no energy term
    assert total.tolist() == [
        sum(terms[k][i] for k in terms) for i in range(2)
    ]  # Eq. 17, the sum in that order
    assert phi == pytest.approx([0.0, 50 * bell])
    potential = env.EnvConfig(traversal="potential", alt_near_wall=0.0, energy_cost=10.0)
    _, _, terms = env.reward(potential, *args, np.array([0.0, 50.0]), energy)
    assert terms["energy"] == pytest.approx([-0.464, -5.406])  # 10 per kJ of Eq. 1 energy
    _, _, terms = env.reward(
        dataclasses.replace(potential, energy_near_wall=0.0), *args, np.array([0.0, 50.0]), energy
    )
    assert terms["energy"] == pytest.approx([-0.464, 0.0])  # suspended while L_obstacle = 1
    assert terms["traversal"] == pytest.approx(
        [0.0, 0.995 * 50 * bell - 50]
    )  # gamma Phi(s') - Phi(s)
    assert terms["altitude"].tolist() == [0.0, 0.0]  # suspended while L_obstacle = 1
    # Eq. 15 bell at h_obs = 1.5 + 0.5 m: exp(-(z - 2)^2 / 0.5).
    pos = np.array(
        [[16.0, 25, 2.0], [16.0, 25, 3.0], [14.0, 25, 2.0], [21.0, 25, 0.0], [20.2, 25, 2.5]]
    )
    crossed, bell, near = env.traversal_bell(m, pos, cfg)
    assert near[:, 0].tolist() == [True, True, False, False, True]
    assert crossed[:, 0].tolist() == [
        False,
        False,
        False,
        True,
        False,
    ]  # above the wall is not past its far face
    np.testing.assert_allclose(
        bell[:, 0], [1.0, math.exp(-2.0), 0.0, 0.0, math.exp(-0.5)]
    )  # 6 m away: L = 0
    np.testing.assert_allclose(
        env.traversal_potential(m, pos, cfg), [50, 50 * math.exp(-2), 0, 50, 50 * math.exp(-0.5)]
    )


def test_a_step_reward_is_the_sum_of_the_terms():
    """A flight step toward the goal, action change from (0,0,0): Eq. 17 by hand."""
    e = AmphibiousEnv(Map(start=(5, 25, 3), goal=(45, 25, 0)), num_envs=1)
    _, r, *_ = e.step(np.array([[0.6, 0.0, 0.8]]))  # moves (1.2, 0, 1.6)
    d0, d1 = math.hypot(40, 3), math.hypot(38.8, 4.6)
    expected = (d0 - d1) - 5.0 * (4.6 - 0.2) - 0.1 - 0.1 * (0.36 + 0.64)
    assert r[0] == pytest.approx(expected)
    e = AmphibiousEnv(Map(start=(5, 25, 3), goal=(45, 25, 0)), num_envs=1, energy_cost=10.0)
    _, r, *_ = e.step(np.array([[0.6, 0.0, 0.8]]))  # 2 m flown: 540.6 J of Eq. 1
    assert r[0] == pytest.approx(expected - 10 * 0.5406)
    _, r, term, _, info = AmphibiousEnv(Map(start=(44.5, 25, 0), goal=(45, 25, 0)), 1).step(
        np.array([[1.0, 0, 0]])
    )
    assert term[0] and info["final"]["success"][0]  # 0.5 m from the goal
    assert r[0] == pytest.approx(0.5 - 0.5 - 0.1 - 0.1 + 800)  # D 0.5 -> 0.5 (overshoot)


# -- the obstacle-traversal term: the potential cannot be farmed, the literal one can -----
WALL = Map(boxes=[[20, 0, 0, 20.5, 50, 1.5]], walls=[0], start=(5, 25, 0), goal=(45, 25, 0))


def scripted_return(traversal, policy, steps=800, **overrides):
    """One episode of a scripted policy a(pos, t) on the wall map; returns (return, success)."""
    e = AmphibiousEnv(WALL, num_envs=1, traversal=traversal, **overrides)
    pos = e.pos.copy()
    for t in range(steps):
        _, _, _, _, info = e.step(policy(pos[0], t)[None])
        if info["done"][0]:
            return info["final"]["return"][0], bool(info["final"]["success"][0])
        pos = info["position"]
    raise AssertionError("episode did not end")


def climb_to(p, z):  # vertical action that reaches height z without overshooting
    speed = 2.0 if p[2] > 0.2 else 1.0
    return np.clip((z - p[2]) / speed, -1.0, 1.0)


def hop(p, t):  # drive, climb to h_obs = 2 m in front of the wall, fly over, land, drive
    if p[0] < 18.0:
        return np.array([1.0, 0, 0])
    if p[0] < 21.5:
        return np.array([0, 0, climb_to(p, 2.0)]) if p[2] < 2.0 else np.array([1.0, 0, 0])
    return np.array([0, 0, climb_to(p, 0.0)]) if p[2] > 0 else np.array([1.0, 0, 0])


def hover(p, t):  # drive up to the wall, climb to h_obs = 2 m and stay there
    if p[0] < 18.0:
        return np.array([1.0, 0, 0])
    return np.array([0, 0, climb_to(p, 2.0)])


def shuttle(p, t):  # toward the wall at h_obs, away from it at 3 m, for the whole episode
    if p[0] < 16.0 and p[2] < 1.9:
        return (
            np.array([1.0, 0, 0]) if p[2] < 0.1 or p[0] < 15 else np.array([0, 0, climb_to(p, 2.0)])
        )
    if p[0] < 15.0 and p[2] < 1.9:
        return np.array([0, 0, climb_to(p, 2.0)])
    phase = t % 4  # 2 m toward the wall, up 1 m, 2 m back, down 1 m
    return [
        np.array([1.0, 0, 0]),
        np.array([0, 0, 0.5]),
        np.array([-1.0, 0, 0]),
        np.array([0, 0, -0.5]),
    ][phase]


def test_suspending_the_altitude_penalty_near_walls_still_cannot_be_farmed():
    """With Eq. 11 suspended while L_obstacle = 1 (alt_near_wall = 0), measured: hop +868,
    hover -214, shuttle -227 with the potential term; the hop earns 30 more than with
    the penalty, the 6 steps near the wall in the air."""
    kw = dict(alt_near_wall=0.0)
    hop_free, ok = scripted_return("potential", hop, **kw)
    assert ok and hop_free == pytest.approx(scripted_return("potential", hop)[0] + 30.0, abs=1.0)
    assert scripted_return("potential", hover, **kw)[0] < -200
    assert scripted_return("potential", shuttle, **kw)[0] < -200


def test_potential_traversal_term_cannot_be_farmed_and_literal_can():
    """Measured: potential hop +838, hover -7,282, shuttle -3,367; literal hop +915,
    hover +32,085, shuttle +8,800 (hovering at h_obs earns 35 x the hop)."""
    hop_pot, ok = scripted_return("potential", hop)
    assert ok and hop_pot > 800  # reaches the goal
    hover_pot, _ = scripted_return("potential", hover)
    shuttle_pot, _ = scripted_return("potential", shuttle)
    assert hover_pot < -7000 and shuttle_pot < -3000  # loitering costs
    hop_lit, ok = scripted_return("literal", hop)
    hover_lit, _ = scripted_return("literal", hover)
    shuttle_lit, _ = scripted_return("literal", shuttle)
    assert (
        ok and hover_lit > 30 * hop_lit and shuttle_lit > 9 * hop_lit
    )  # the literal term is farmed


# -- episodes: autoreset, truncation, metrics, seeding, exploring starts -----------------
def test_autoreset_keeps_the_final_observation_and_totals():
    e = AmphibiousEnv(OPEN, num_envs=2, max_steps=3)
    obs0, _ = e.reset()
    for _ in range(3):
        obs, r, term, trunc, info = e.step(np.array([[1.0, 0, 0], [0.0, 1.0, 0]]))
    assert trunc.tolist() == [True, True] and not term.any()  # truncated, not terminal
    assert info["final"]["steps"].tolist() == [3, 3]
    assert info["final_obs"][0, 0] * 50 == pytest.approx(8.0, abs=1e-5)  # x after 3 m
    np.testing.assert_array_equal(obs, obs0)  # the new episode's start
    assert info["totals"]["steps"].tolist() == [0, 0]


def test_first_step_after_an_autoreset_pays_what_a_fresh_episode_pays():
    """An episode truncated just after the hop (potential 50, last action a climb or a drive)
    restarts before the wall: its first step then earns exactly what the first step of a fresh env
    earns, with the traversal potential and the previous action (the smoothness term's a_{t-1} = 0)
    of the new episode, not the old one's."""
    probe = AmphibiousEnv(WALL, num_envs=1, traversal="potential")
    for k in range(200):
        _, _, _, _, info = probe.step(hop(probe.pos[0], k)[None])
        if info["position"][0, 0] > 20.6:
            break
    e = AmphibiousEnv(WALL, num_envs=1, max_steps=k + 2, traversal="potential")
    for t in range(k + 2):
        last = hop(e.pos[0], t)
        _, _, _, trunc, info = e.step(last[None])
    assert trunc[0] and info["final"]["position"][0, 0] > 20.5  # ended past the wall
    assert env.traversal_potential(WALL, info["final"]["position"], e.cfg)[0] == pytest.approx(50.0)
    a = np.array([[0.0, 0.6, 0.0]])  # unlike the last action
    assert not np.allclose(a[0], last)
    _, r_after, *_ = e.step(a)
    _, r_fresh, *_ = AmphibiousEnv(WALL, num_envs=1, max_steps=k + 2, traversal="potential").step(a)
    assert r_after[0] == pytest.approx(r_fresh[0], abs=1e-9)
    assert r_fresh[0] == pytest.approx(
        -0.1 - 0.1 * 0.36 + (40.0 - math.hypot(40.0, 0.6)), abs=1e-9
    )  # Eq. 13, 14, 10


def test_the_traversal_term_keeps_the_crossing_at_termination():
    """Phi is not zeroed at a terminal state: with gamma = 1 the traversal terms of an episode add
    up to Phi(s_T) - Phi(s_0), so a crash just after the hop keeps the wall's beta = 50 (the return
    with beta = 50 minus the one with beta = 0 on the same flight), and a crash into the wall at 1.2
    m keeps the bell's 50 exp(-(1.2 - 2)^2 / sigma) (sigma = 0.5 m^2, the paper's)."""
    m = Map(
        boxes=[[20, 0, 0, 20.5, 50, 1.5], [23, 0, 0, 24, 50, 3]],
        walls=[0],
        start=(5, 25, 0),
        goal=(45, 25, 0),
    )

    def crash_after(p, t):  # hop at h_obs = 2 m and fly on into the box at x = 23
        if p[0] < 18.0:
            return np.array([1.0, 0, 0])
        return (
            np.array([0, 0, climb_to(p, 2.0)])
            if p[2] < 2.0 and p[0] < 21
            else np.array([1.0, 0, 0])
        )

    def crash_into(p, t):  # climb to 1.2 m in front of the 1.5 m wall, then fly into it
        if p[0] < 18.0:
            return np.array([1.0, 0, 0])
        return np.array([0, 0, climb_to(p, 1.2)]) if p[2] < 1.2 else np.array([1.0, 0, 0])

    def episode(policy, beta):
        e = AmphibiousEnv(m, num_envs=1, gamma=1.0, beta=beta, traversal="potential")
        for t in range(300):
            _, _, _, _, info = e.step(policy(e.pos[0], t)[None])
            if info["done"][0]:
                return info["final"]
        raise AssertionError("episode did not end")

    for policy, end_x, phi_end in (
        (crash_after, 23.0, 50.0),
        (crash_into, 20.0, 50.0 * math.exp(-0.64 / 0.5)),
    ):
        with_term, without = episode(policy, 50.0), episode(policy, 0.0)
        assert with_term["collision"][0] and with_term["position"][0, 0] == pytest.approx(
            end_x, abs=0.01
        )
        assert with_term["return"][0] - without["return"][0] == pytest.approx(phi_end, abs=0.01)


def test_episode_totals_add_up_the_steps():
    e = AmphibiousEnv(3, num_envs=4, seed=3)
    rng = np.random.default_rng(0)
    ret, finished = np.zeros(4), []
    for _ in range(40):
        _, r, _, _, info = e.step(rng.uniform(-0.3, 1, (4, 3)))
        ret += r
        done = info["done"]
        np.testing.assert_allclose(info["final"]["return"][done], ret[done])
        assert (
            np.isnan(info["final"]["return"][~done]).all()
            and np.isnan(info["final"]["position"][~done]).all()
        )
        assert not (
            info["final"]["success"] | info["final"]["collision"] | info["final"]["truncated"]
        )[~done].any()
        finished += [{k: v[i] for k, v in info["final"].items()} for i in np.flatnonzero(done)]
        ret[done] = 0.0
        np.testing.assert_allclose(info["totals"]["return"], ret)
    assert finished
    ep = {k: np.array([f[k] for f in finished]) for k in finished[0]}
    np.testing.assert_allclose(ep["path_length"], ep["flight_length"] + ep["ground_length"])
    np.testing.assert_allclose(
        ep["energy_J"], 46.4 * ep["ground_length"] + 270.3 * ep["flight_length"]
    )


def test_same_seed_gives_the_same_episode():
    def run(seed):
        e = AmphibiousEnv(
            2, num_envs=8, seed=seed, start_jitter=1.5, goal_jitter=1.5, explore_starts=0.5
        )
        rng = np.random.default_rng(seed)
        out = [e.reset()[0]]
        for _ in range(100):
            obs, r, term, trunc, info = e.step(rng.uniform(-1, 1, (8, 3)))
            out += [obs, r, term]
        return out

    a, b, c = run(5), run(5), run(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))
    e = AmphibiousEnv(1, num_envs=4, seed=0, start_jitter=1.5)
    first, again = e.reset(seed=9)[0], e.reset(seed=9)[0]
    np.testing.assert_array_equal(first, again)  # a seed restarts the generator
    assert not np.array_equal(e.reset()[0], again)  # no seed: it carries on


def test_jittered_and_exploring_starts_are_free_and_where_they_should_be():
    m = make_map(3)
    e = AmphibiousEnv(m, num_envs=200, seed=1, start_jitter=1.5, goal_jitter=1.5)
    assert np.linalg.norm(e.pos - m.start, axis=1).max() <= 1.5 and (e.pos[:, 2] == 0).all()
    assert np.linalg.norm(e.goal - m.goal, axis=1).max() <= 1.5
    assert np.linalg.norm(e.pos - m.start, axis=1).std() > 0.2
    x = AmphibiousEnv(m, num_envs=200, seed=1, explore_starts=1.0)
    assert not m.occupied(x.pos).any() and (x.pos[:, 2] == 0).all()
    gap = (m.wall_near[None] - x.pos[:, m.wall_axis]) * m.wall_sign  # metres before each wall
    front = ((gap >= 1.0) & (gap <= 10.0)).any(1)
    assert front.all()
    assert set(np.argmax((gap >= 1.0) & (gap <= 10.0), 1)) == {0, 1}  # both walls used
    air = AmphibiousEnv(m, num_envs=200, seed=2, explore_starts=1.0, explore_air=1.0)
    wall = np.argmax(
        (((m.wall_near[None] - air.pos[:, m.wall_axis]) * m.wall_sign) >= 1.0)
        & (((m.wall_near[None] - air.pos[:, m.wall_axis]) * m.wall_sign) <= 10.0),
        1,
    )
    above = air.pos[:, 2] - m.wall_height[wall]
    assert above.min() >= 0.25 and above.max() <= 1.5 and not m.occupied(air.pos).any()
    anywhere = AmphibiousEnv(
        OPEN, num_envs=400, seed=3, explore_starts=1.0
    )  # a map without walls: anywhere
    assert (
        anywhere.pos[:, 0].min() < 10
        and anywhere.pos[:, 0].max() > 40
        and (anywhere.pos[:, 2] == 0).all()
    )


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown env id 4"):
        make_map(4)
    with pytest.raises(ValueError, match="unknown option"):
        AmphibiousEnv(1, num_envs=1, etaa=2.0)
    with pytest.raises(ValueError, match="num_envs must be at least 1, got 0"):
        AmphibiousEnv(1, num_envs=0)
    for option, message in (
        (dict(traversal="both"), "traversal must be 'literal' or 'potential', got 'both'"),
        (dict(goal_local=-1), "goal_local must be a distance >= 0 m"),
        (dict(explore_starts=1.5), r"explore_starts must be a share in \[0, 1\], got 1.5"),
        (dict(task="learnable", start_jitter=-1), "start_jitter must be a radius >= 0 m"),
    ):
        with pytest.raises(ValueError, match=message):
            AmphibiousEnv(1, num_envs=1, **option)
    with pytest.raises(
        ValueError, match=r"each cross-map wall height must lie in \(0, 20\) m, got \[-1\]"
    ):
        make_map(1, wall_heights=(-1,))
    with pytest.raises(ValueError, match="the map seed must be an integer >= 0, got -9000"):
        make_map(1, seed=-9000)


# -- tasks, the observation's range and the Gymnasium adapter -------------------------------
LEARNABLE = dict(
    traversal="potential",
    sigma_over=2.0,
    alt_near_wall=0.0,
    goal_local=5.0,
    explore_starts=0.75,
    explore_air=0.5,
    start_jitter=1.5,
    goal_jitter=1.5,
)


def test_options_must_have_their_types_counts_true_integers():
    """Every option has EnvConfig's type, checked when an env is made (from Python as from
    --env-kwargs): num_envs and max_steps are counts (2.5 is not silently 2; '4' and True are
    refused; numpy's integers are fine), a float setting takes any real number but no bool or
    string, traversal a string."""
    for bad, shown in ((2.5, "2.5"), ("4", "'4'"), (True, "True")):
        with pytest.raises(
            ValueError, match=f"AmphibiousEnv: num_envs must be an int, got {shown}$"
        ):
            AmphibiousEnv(Map(), num_envs=bad)
    with pytest.raises(ValueError, match=r"AmphibiousEnv: max_steps must be an int, got 2.5$"):
        AmphibiousEnv(Map(), num_envs=1, max_steps=2.5)
    for name, bad, shown in (
        ("sigma_over", "big", "'big'"),
        ("sigma_over", True, "True"),
        ("traversal", None, "None"),
    ):
        with pytest.raises(
            ValueError, match=f"AmphibiousEnv: {name} must be a (float|str), got {shown}$"
        ):
            AmphibiousEnv(Map(), num_envs=1, **{name: bad})
    with pytest.raises(
        ValueError, match=r"unknown option\(s\) \['etaa'\] \(EnvConfig has v_ground, v_air"
    ):
        AmphibiousEnv(Map(), num_envs=1, etaa=1.0)
    with pytest.raises(ValueError, match="num_envs must be at least 1, got 0"):
        AmphibiousEnv(Map(), num_envs=0)
    e = AmphibiousEnv(
        Map(), num_envs=np.int64(3), max_steps=np.int32(5), sigma_over=np.float32(1), beta=50
    )
    assert (
        e.num_envs == 3 and type(e.num_envs) is int and e.pos.shape == (3, 3) and e.cfg.beta == 50
    )


def test_maps_must_be_none_a_count_fresh_or_a_list_of_maps():
    rule = (
        r"AmphibiousEnv: maps must be None, a list of Maps, or a count K >= 1 or 'fresh' with "
        r"env_id 1, 2 or 3; got "
    )
    for bad, shown in (
        (True, "True"),
        (False, "False"),
        (0, "0"),
        (-2, "-2"),
        (2.5, "2.5"),
        ("4", "'4'"),
        ("Fresh", "'Fresh'"),
        ([], r"\[\]"),
        ([1, 2], r"\[1, 2\]"),
    ):
        with pytest.raises(ValueError, match=rule + shown + "$"):
            AmphibiousEnv(1, num_envs=2, maps=bad)
    e = AmphibiousEnv(1, num_envs=2, maps=np.int64(2))  # numpy's integers are counts
    assert [m.name for m in e.pool] == [
        f"env1-seed{env.MAP_SEEDS['train'][0] + k}" for k in range(2)
    ]


def test_a_seed_must_be_none_or_an_integer_at_least_0():
    e = AmphibiousEnv(Map(), num_envs=2, seed=np.int64(4))
    for bad, shown in ((-1, "-1"), (1.5, "1.5"), ("3", "'3'"), (True, "True")):
        with pytest.raises(
            ValueError, match=f"AmphibiousEnv: seed must be None or an integer >= 0, got {shown}$"
        ):
            e.reset(seed=bad)
        with pytest.raises(
            ValueError, match=f"AmphibiousEnv: seed must be None or an integer >= 0, got {shown}$"
        ):
            AmphibiousEnv(Map(), num_envs=2, seed=bad)
    np.testing.assert_array_equal(
        e.reset(seed=np.int64(4))[0], AmphibiousEnv(Map(), num_envs=2, seed=4).reset(seed=4)[0]
    )
    e.reset(seed=None)  # None carries the generator on


@pytest.mark.parametrize("maps", [None, 4, "fresh"])
def test_a_population_runs_each_members_envs_as_an_env_of_their_own_bit_for_bit(maps):
    """seed=[7, 8, 9]: three members of 4 envs in one env, each member's block the same numbers,
    step by step through resets (exploring starts, jitter, 4 maps drawn, fresh maps), as
    AmphibiousEnv(num_envs=4, seed=s) alone; a list of seeds reseeds every member."""
    kw = dict(env_id=3, num_envs=4, task="learnable", maps=maps, max_steps=25)
    pop, alone = (
        AmphibiousEnv(seed=[7, 8, 9], **kw),
        [AmphibiousEnv(seed=s, **kw) for s in (7, 8, 9)],
    )
    assert pop.num_envs == 12 and pop.member.tolist() == [0] * 4 + [1] * 4 + [2] * 4
    acts = np.random.default_rng(0).uniform(-1, 1, (60, 12, 3))
    ends = 0
    for a in acts:
        got = pop.step(a)
        for k, e in enumerate(alone):
            want, rows = e.step(a[4 * k : 4 * k + 4]), slice(4 * k, 4 * k + 4)
            for x, y in zip(got[:4], want[:4], strict=True):
                np.testing.assert_array_equal(x[rows], y)
            for key in ("final_obs", "position"):
                np.testing.assert_array_equal(got[4][key][rows], want[4][key])
        ends += got[4]["done"].sum()
    assert ends >= 12  # every env has begun a new episode at least once
    first = pop.reset(seed=[8, 9, 10])[0]
    np.testing.assert_array_equal(first[:4], AmphibiousEnv(seed=8, **kw).reset(seed=8)[0])
    np.testing.assert_array_equal(first[8:], AmphibiousEnv(seed=10, **kw).reset(seed=10)[0])
    with pytest.raises(ValueError, match=r"seed must be None or a list of 3 integers >= 0 \(a"):
        pop.reset(seed=[1, 2])


def test_maps_of_names_the_uses_and_refuses_bad_counts(monkeypatch):
    assert env.maps_of(3, "validation", 0) == []
    assert [m.name for m in env.maps_of(1, "test", np.int64(2))] == [
        "env1-seed20000",
        "env1-seed20001",
    ]

    def no_map(*args, **kwargs):
        raise AssertionError("maps_of made a map before refusing its arguments")

    monkeypatch.setattr(env, "make_map", no_map)  # refused before any map is made
    with pytest.raises(
        ValueError, match="maps_of: use must be one of 'train', 'validation', 'test', got 'nope'$"
    ):
        env.maps_of(3, "nope", 2)
    with pytest.raises(
        ValueError,
        match=r"maps_of: use must be one of 'train', 'validation', 'test', got \['test'\]$",
    ):
        env.maps_of(3, ["test"], 2)
    for bad, shown in ((-1, "-1"), (2.5, "2.5"), ("2", "'2'"), (True, "True"), (20000, "20000")):
        with pytest.raises(
            ValueError,
            match=r"maps_of: k must be an integer in \[0, 10000\] "
            rf"\(the validation seeds 10000-19999\), got {shown}$",
        ):
            env.maps_of(3, "validation", bad)


def test_map_seed_ranges_are_disjoint_and_maps_of_stays_in_its_range(monkeypatch):
    """The train, validation and test seeds (each lo <= seed < hi) never meet, and maps_of gives a
    use's first k seeds in order for every k up to the whole range, and refuses the first count that
    would leave it."""
    ranges = list(env.MAP_SEEDS.items())
    assert [use for use, _ in ranges] == ["train", "validation", "test"]
    assert all(
        isinstance(lo, int) and isinstance(hi, int) and 0 <= lo < hi for _, (lo, hi) in ranges
    )
    for i, (a, (lo_a, hi_a)) in enumerate(ranges):
        for b, (lo_b, hi_b) in ranges[i + 1 :]:
            assert hi_a <= lo_b or hi_b <= lo_a, (a, b)  # no seed in both
    monkeypatch.setattr(
        env, "make_map", lambda env_id, seed: seed
    )  # the seeds maps_of asks for, without the maps
    for use, (lo, hi) in ranges:
        assert env.maps_of(3, use, 3) == [lo, lo + 1, lo + 2]
        assert env.maps_of(3, use, hi - lo) == list(range(lo, hi))  # the whole range, in order
        with pytest.raises(
            ValueError,
            match=rf"maps_of: k must be an integer in \[0, {hi - lo}\] "
            rf"\(the {use} seeds {lo}-{hi - 1}\), got {hi - lo + 1}$",
        ):
            env.maps_of(3, use, hi - lo + 1)  # its last seed would be the next use's


def test_planner_resolution_must_be_a_finite_number_above_0():
    for bad, shown in (
        (0, "0"),
        (-0.5, "-0.5"),
        (float("nan"), "nan"),
        (float("inf"), "inf"),
        ("0.5", "'0.5'"),
        (None, "None"),
        (True, "True"),
    ):
        with pytest.raises(
            ValueError,
            match=r"plan_energy_optimal: resolution must be a finite number > 0 \(metres\), "
            f"got {shown}$",
        ):
            plan_energy_optimal(Map(), bad)
    assert plan_energy_optimal(Map(), np.int64(1))["energy_J"] == pytest.approx(46.4 * 40 * 2**0.5)


@pytest.mark.end_to_end
def test_planner_command_line_refuses_bad_numbers_in_one_line():
    for flag, value in (
        ("--resolution", "0"),
        ("--resolution", "-0.5"),
        ("--resolution", "nan"),
        ("--map-seed", "-1"),
    ):
        run = subprocess.run(
            [sys.executable, str(HERE / "planner.py"), "--env", "1", flag, value],
            capture_output=True,
            text=True,
            cwd=HERE,
            timeout=120,
        )
        err = run.stderr
        assert run.returncode != 0 and run.stdout == "" and "Traceback" not in err, (
            flag,
            value,
            err,
        )
        assert (
            err.startswith("planner.py: error: ") and err.count("\n") == 1 and err.strip() != ""
        ), (flag, value, err)
        assert f"{flag} must be" in err and err.rstrip().endswith(f"got {value}"), (
            flag,
            value,
            err,
        )


def test_the_paper_task_is_envconfigs_defaults_and_the_learnable_task_holds_the_kits_deviations():
    assert (
        AmphibiousEnv(3, num_envs=1).cfg == env.EnvConfig()
        and env.EnvConfig().traversal == "literal"
    )
    e = AmphibiousEnv(3, num_envs=1, task="learnable")
    assert {
        k: getattr(e.cfg, k) for k in LEARNABLE
    } == LEARNABLE and e.obs_dim == env.OBS_DIM + 2  # + goal_local
    assert all(
        getattr(e.cfg, f.name) == f.default
        for f in dataclasses.fields(env.EnvConfig)
        if f.name not in LEARNABLE
    )
    o = AmphibiousEnv(
        3, num_envs=1, task="learnable", sigma_over=0.5, goal_local=0.0
    )  # overrides win
    assert (o.cfg.sigma_over, o.cfg.goal_local, o.obs_dim, o.cfg.traversal) == (
        0.5,
        0.0,
        env.OBS_DIM,
        "potential",
    )
    with pytest.raises(ValueError, match=r"unknown task 'learn' \(choose 'paper' or 'learnable'\)"):
        AmphibiousEnv(3, task="learn")


def test_goal_local_appends_the_clipped_x_y_goal_offset_and_keeps_the_paper_state():
    """goal_local 5 (the learnable task's) adds (dx, dy) / 5 m, clipped to [-1, 1], after the
    numbers of the paper's state (env.STATE), which stay as they were."""
    base, local = (
        AmphibiousEnv(env_id=3, num_envs=1, seed=0),
        AmphibiousEnv(env_id=3, num_envs=1, seed=0, goal_local=5),
    )
    assert base.obs_layout == env.STATE and local.obs_layout == env.STATE + (("goal_local", 2),)
    assert (base.obs_dim, local.obs_dim) == (env.OBS_DIM, env.OBS_DIM + 2)
    local.pos[0] = local.goal[0] + [
        -2.0,
        8.0,
        1.5,
    ]  # the goal 2 m ahead in x, 8 m back in y, 1.5 m below
    o = local._observe()[0]
    np.testing.assert_allclose(o[parts(local.obs_layout)["goal_local"]], [0.4, -1.0], rtol=1e-6)
    base.pos[0] = local.pos[0]
    np.testing.assert_array_equal(o[: env.OBS_DIM], base._observe()[0])


def test_the_observation_bounds_hold_at_the_map_edges():
    """pos / (50, 50, 20) in [0, 1], vel / 2 m/s and the goal offset / map size in [-1, 1],
    D / diagonal and LiDAR / 10 m in [0, 1], the goal-local pair in [-1, 1]; a crash into the map's
    side stops a hair outside it (x = -1e-10)."""
    e = AmphibiousEnv(
        Map(start=(0.5, 25, 0), goal=(45, 25, 0)),
        num_envs=1,
        task="learnable",
        explore_starts=0.0,
        start_jitter=0.0,
    )
    assert (
        e.obs_low.shape == e.obs_high.shape == (env.OBS_DIM + 2,) and e.obs_low.dtype == np.float32
    )
    low, high = (
        {name: b[cut].tolist() for name, cut in parts(e.obs_layout).items()}
        for b in (e.obs_low, e.obs_high)
    )
    want_low = {
        "position": [0, 0, 0],
        "velocity": [-1, -1, -1],
        "goal": [-1, -1, -1, 0],
        "lidar": [0] * env.N_RAYS,
        "goal_local": [-1, -1],
    }
    assert low.keys() == high.keys() == want_low.keys()
    for name, want in want_low.items():
        np.testing.assert_allclose(low[name], want, atol=1e-7, err_msg=name)
        np.testing.assert_allclose(high[name], [1] * len(want), atol=1e-7, err_msg=name)
    assert e.act_low.tolist() == [-1, -1, -1] and e.act_high.tolist() == [1, 1, 1]
    _, _, term, _, info = e.step(np.array([[-1.0, 0, 0]]))
    last = info["final_obs"][0]
    assert term[0] and last[0] < 0 and (e.obs_low <= last).all() and (last <= e.obs_high).all()


def test_gymnasium_adapter_follows_the_vector_env_conventions_with_same_step_autoreset():
    """The loop of CleanRL's PPO on the adapter (the learnable task, 4 envs, a 30-step limit so that
    both episode ends occur), against the same AmphibiousEnv stepped alongside with
    the same actions."""
    gym = pytest.importorskip(
        "gymnasium", reason="gymnasium is optional (requirements.txt): only the adapter needs it"
    )
    from gymnasium_env import AmphibiousVectorEnv

    envs = AmphibiousVectorEnv(1, num_envs=4, seed=0, max_steps=30)
    twin = AmphibiousEnv(1, num_envs=4, seed=0, task="learnable", max_steps=30)
    assert isinstance(envs, gym.vector.VectorEnv) and envs.num_envs == 4
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert isinstance(
        envs.single_observation_space, gym.spaces.Box
    ) and envs.single_observation_space.shape == (env.OBS_DIM + 2,)
    assert envs.observation_space.shape == (4, env.OBS_DIM + 2) and envs.action_space.shape == (
        4,
        3,
    )
    assert (envs.single_action_space.low.tolist(), envs.single_action_space.high.tolist()) == (
        [-1] * 3,
        [1] * 3,
    )
    since = np.full(4, time.perf_counter())  # each env's episode began after this
    next_obs, infos = envs.reset(seed=3)
    obs, _ = twin.reset(seed=3)
    np.testing.assert_array_equal(next_obs, obs)
    assert infos["_position"].all() and infos["position"].shape == (4, 3)
    envs.action_space.seed(3)
    ret, length, ends = np.zeros(4), np.zeros(4, int), {"terminated": 0, "truncated": 0}
    for _ in range(300):
        assert envs.observation_space.contains(next_obs)
        action = envs.action_space.sample()
        t0 = time.perf_counter()
        next_obs, reward, terminations, truncations, infos = envs.step(action)
        obs, r, term, trunc, info = twin.step(action)
        np.testing.assert_array_equal(next_obs, obs)  # a finished env's next obs: its reset's
        np.testing.assert_array_equal(reward, r)
        assert terminations.tolist() == term.tolist() and truncations.tolist() == trunc.tolist()
        ret, length = ret + reward, length + 1
        done = terminations | truncations
        ends["terminated"] += terminations.sum()
        ends["truncated"] += truncations.sum()
        if not done.any():
            assert not {"final_obs", "final_info", "episode"} & set(infos)
            continue
        for key in ("_final_obs", "_final_info", "_episode"):  # True exactly for the finished envs
            assert infos[key].tolist() == done.tolist()
        for i in range(4):
            if done[i]:
                np.testing.assert_array_equal(infos["final_obs"][i], info["final_obs"][i])
                assert envs.single_observation_space.contains(infos["final_obs"][i])
                assert not np.array_equal(infos["final_obs"][i], next_obs[i])
            else:
                assert infos["final_obs"][i] is None
        episode = infos["episode"]
        assert (
            episode["r"][done].tolist() == ret[done].tolist() and (episode["r"][~done] == 0).all()
        )
        assert (
            episode["l"][done].tolist() == length[done].tolist() and episode["l"].dtype.kind == "i"
        )
        assert (episode["t"][done] >= 0).all() and (episode["t"][~done] == 0).all()
        assert (
            episode["t"][done] <= time.perf_counter() - since[done] + 1e-6
        ).all()  # the episode's own seconds
        since[done] = t0
        fin = infos["final_info"]  # CleanRL's read of the same numbers
        assert (
            fin["_episode"].tolist() == done.tolist()
            and fin["episode"]["r"].tolist() == episode["r"].tolist()
        )
        assert (
            fin["success"].tolist() == info["final"]["success"].tolist()
            and fin["_success"].tolist() == done.tolist()
        )
        np.testing.assert_array_equal(fin["steps"][done], info["final"]["steps"][done])
        ret[done], length[done] = 0.0, 0
    assert ends["terminated"] > 4 and ends["truncated"] > 4
    envs.close()


def test_next_step_autoreset_gives_the_last_obs_then_the_new_start_and_ignores_that_action():
    """Next-step autoreset (4 envs, a 30-step limit): the step that ends an episode returns env.py's
    final_obs and its reward and flags; the env's next step its reset's observation, reward 0, no
    flags, whatever its action (a second adapter given other actions there agrees to the bit), and
    that step counts in no episode (final steps = the steps the learner took, 30 at a truncation). A
    twin AmphibiousEnv, given a zero action where the adapter holds an env, runs alongside for the
    first 31 steps (the first episodes and their held steps: the twin counts a held step, so from
    then on it may truncate a step early)."""
    gym = pytest.importorskip(
        "gymnasium", reason="gymnasium is optional (requirements.txt): only the adapter needs it"
    )
    from gymnasium_env import AmphibiousVectorEnv

    envs, other = (
        AmphibiousVectorEnv(1, num_envs=4, seed=0, max_steps=30, autoreset_mode=mode)
        for mode in ("NextStep", gym.vector.AutoresetMode.NEXT_STEP)
    )
    twin = AmphibiousEnv(1, num_envs=4, seed=0, task="learnable", max_steps=30)
    assert (
        envs.metadata["autoreset_mode"]
        == other.metadata["autoreset_mode"]
        == gym.vector.AutoresetMode.NEXT_STEP
    )
    assert (
        AmphibiousVectorEnv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    )  # per instance
    obs, _ = envs.reset(seed=3)
    other.reset(seed=3)
    np.testing.assert_array_equal(obs, twin.reset(seed=3)[0])
    rng, held, new_start = np.random.default_rng(3), np.zeros(4, bool), obs
    ret, length, seen = (
        np.zeros(4),
        np.zeros(4, int),
        {"held": 0, "terminated": 0, "truncated": 0, "twin": set()},
    )
    for step in range(200):
        action = rng.uniform(-1, 1, (4, 3))
        out = envs.step(action)
        obs, reward, terminations, truncations, infos = out
        twisted = other.step(
            np.where(held[:, None], rng.uniform(-1, 1, (4, 3)), action)
        )  # other held actions
        for mine, theirs in zip(
            out[:4] + (infos["position"],), twisted[:4] + (twisted[4]["position"],), strict=True
        ):
            np.testing.assert_array_equal(mine, theirs)
        assert set(infos) == set(twisted[4])
        done = terminations | truncations
        assert (reward[held] == 0).all() and not done[held].any()
        if step <= 30:  # the twin: env.py's own numbers
            o, r, term, trunc, info = twin.step(np.where(held[:, None], 0.0, action))
            np.testing.assert_array_equal(
                obs[held], new_start[held]
            )  # the reset's observation, as env.py gave it
            np.testing.assert_array_equal(
                obs[~held], info["final_obs"][~held]
            )  # the last one where an episode ended
            np.testing.assert_array_equal(reward[~held], r[~held])
            assert terminations.tolist() == term.tolist() and truncations.tolist() == trunc.tolist()
            new_start = o
            seen["twin"] |= {
                ("terminated" if term[i] else "truncated") for i in np.flatnonzero(done)
            }
        seen["held"] += held.sum()
        ret, length = ret + reward, length + ~held
        if done.any():
            fin = infos["final_info"]
            assert (
                fin["_success"].tolist() == done.tolist()
                and "final_obs" not in infos
                and "episode" not in infos
            )
            assert (
                fin["return"][done].tolist() == ret[done].tolist()
            )  # summed from the rewards returned
            assert fin["steps"][done].tolist() == length[done].tolist()  # the steps not held
            assert (length[truncations] == 30).all() and (length[terminations] < 30).all()
            np.testing.assert_array_equal(
                infos["position"][done], fin["position"][done]
            )  # where the episode ended
        ret[done], length[done] = 0.0, 0
        seen["terminated"] += terminations.sum()
        seen["truncated"] += truncations.sum()
        held = done
    assert (
        seen["twin"] == {"terminated", "truncated"}
        and seen["terminated"] > 4
        and seen["truncated"] > 4
    )
    assert seen["held"] == seen["terminated"] + seen["truncated"] - done.sum()


def test_gymnasiums_normalize_and_episode_statistics_wrappers_wrap_the_next_step_adapter():
    """gymnasium.wrappers.vector's NormalizeObservation, TransformObservation and
    RecordEpisodeStatistics on the next-step adapter (4 envs, 200 steps): the episode returns and
    lengths that RecordEpisodeStatistics counts from the rewards and flags are env.py's final return
    and steps, and NormalizeObservation's running mean and variance are those of the observations it
    saw (x / 50 m near 0.3, not its initial 0), which it applies."""
    pytest.importorskip(
        "gymnasium", reason="gymnasium is optional (requirements.txt): only the adapter needs it"
    )
    from gymnasium.wrappers.vector import (
        NormalizeObservation,
        RecordEpisodeStatistics,
        TransformObservation,
    )

    from gymnasium_env import AmphibiousVectorEnv

    seen = []
    stats = RecordEpisodeStatistics(
        AmphibiousVectorEnv(1, num_envs=4, seed=0, max_steps=30, autoreset_mode="NextStep")
    )
    envs = NormalizeObservation(TransformObservation(stats, lambda o: seen.append(o.copy()) or o))
    envs.reset(seed=3)
    envs.action_space.seed(3)
    episodes = 0
    for _ in range(200):
        obs, _, terminations, truncations, infos = envs.step(envs.action_space.sample())
        if "episode" in infos:
            done, fin = terminations | truncations, infos["final_info"]
            assert infos["_episode"].tolist() == done.tolist()
            assert infos["episode"]["r"][done].tolist() == fin["return"][done].tolist()
            assert infos["episode"]["l"][done].tolist() == fin["steps"][done].tolist()
            episodes += done.sum()
    assert episodes > 8 and stats.episode_count == episodes == len(stats.length_queue)
    raw = np.concatenate(seen)  # the reset's and 200 steps' observations
    assert (
        raw.shape == (201 * 4, env.OBS_DIM + 2) and 0.2 < raw[:, 0].mean() < 0.5
    )  # + the goal-local offset
    np.testing.assert_allclose(envs.obs_rms.mean, raw.mean(0), atol=1e-5)
    np.testing.assert_allclose(envs.obs_rms.var, raw.var(0), rtol=1e-3, atol=1e-6)
    mean, var = envs.obs_rms.mean, envs.obs_rms.var
    np.testing.assert_allclose(
        obs, (seen[-1] - mean) / np.sqrt(var + 1e-8), rtol=1e-5, atol=1e-5
    )  # the last step's


def test_gymnasium_adapter_reports_its_autoreset_mode_and_the_next_step_wrappers_refuse_same_step():
    """metadata["autoreset_mode"] is the instance's mode; with same-step autoreset
    NormalizeObservation and TransformObservation refuse the adapter, and RecordEpisodeStatistics
    its "episode" key at the first episode end (a 3-step limit); with next-step autoreset a reset
    after episode ends holds no env (its step is env.py's); a mode the adapter does not offer is
    refused by name."""
    gym = pytest.importorskip(
        "gymnasium", reason="gymnasium is optional (requirements.txt): only the adapter needs it"
    )
    from gymnasium.wrappers.vector import (
        NormalizeObservation,
        RecordEpisodeStatistics,
        TransformObservation,
    )

    from gymnasium_env import AmphibiousVectorEnv

    same = AmphibiousVectorEnv(1, num_envs=2, seed=0, max_steps=3)
    assert (
        same.metadata["autoreset_mode"] == same.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP
    )
    with pytest.raises(ValueError, match="NEXT_STEP"):
        NormalizeObservation(same)
    with pytest.raises(ValueError, match="NEXT_STEP"):
        TransformObservation(same, lambda o: o)
    stats = RecordEpisodeStatistics(same)
    stats.reset(seed=0)
    for _ in range(2):
        stats.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="'episode' but this key already exists"):
        stats.step(np.zeros((2, 3)))  # both envs truncated
    nxt = AmphibiousVectorEnv(1, num_envs=2, seed=0, max_steps=3, autoreset_mode="NextStep")
    twin = AmphibiousEnv(1, num_envs=2, seed=0, task="learnable", max_steps=3)
    assert (
        nxt.metadata["autoreset_mode"] == nxt.autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP
    )
    for _ in range(3):
        *_, truncations, _ = nxt.step(np.zeros((2, 3)))
    assert truncations.all()  # both would be held in the next step, but a reset
    nxt.reset(seed=1)  # starts afresh: no env is held
    twin.reset(seed=1)
    action = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    for mine, theirs in zip(nxt.step(action)[:2], twin.step(action)[:2], strict=True):
        np.testing.assert_array_equal(mine, theirs)
    for mode in ("next-step", gym.vector.AutoresetMode.DISABLED, None):
        with pytest.raises(
            ValueError, match=r"unknown autoreset_mode .*(next-step|Disabled|None).*'SameStep' or "
        ):
            AmphibiousVectorEnv(1, num_envs=2, autoreset_mode=mode)


def test_next_step_autoreset_with_one_step_episodes_alternates_an_episode_end_and_a_new_start():
    """max_steps=1: the held env's zero action ends its episode too, in env.py, which resets it
    anew; the adapter still returns a new start with reward 0 and no flags, so the steps alternate:
    an episode of 1 step (its reward the episode's return), then a new start."""
    pytest.importorskip(
        "gymnasium", reason="gymnasium is optional (requirements.txt): only the adapter needs it"
    )
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    from gymnasium_env import AmphibiousVectorEnv

    envs = RecordEpisodeStatistics(
        AmphibiousVectorEnv(1, num_envs=2, seed=0, max_steps=1, autoreset_mode="NextStep")
    )
    envs.reset(seed=0)
    for step in range(6):
        obs, reward, terminations, truncations, infos = envs.step(np.full((2, 3), 0.5))
        assert (terminations | truncations).tolist() == [
            step % 2 == 0
        ] * 2 and envs.observation_space.contains(obs)
        if step % 2:
            assert reward.tolist() == [0, 0] and not {"episode", "final_info"} & set(infos)
        else:
            assert infos["episode"]["l"].tolist() == infos["final_info"]["steps"].tolist() == [1, 1]
            assert (
                infos["episode"]["r"].tolist()
                == reward.tolist()
                == infos["final_info"]["return"].tolist()
            )
    assert envs.episode_count == 6


def test_sb3_view_gives_terminal_observations_truncations_and_monitor_episodes_as_sb3_reads_them():
    """The SB3 VecEnv view stepped by hand (4 envs, a 30-step limit, 150 steps) against a twin
    AmphibiousEnv: its observations, rewards and dones are env.py's (same-step autoreset),
    "TimeLimit.truncated" is True exactly for truncations, "terminal_observation" is env.py's
    final_obs, and "episode" (r, l, t) and "is_success" are the finished episode's return (to 6
    digits), steps, seconds since the view was made and success, as Monitor's; env_method, get_attr
    and set_attr reach the one batched env."""
    pytest.importorskip(
        "stable_baselines3", reason="stable-baselines3 is optional (requirements.txt): for tests"
    )
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import VecEnv

    from gymnasium_env import sb3_vec_env

    made = time.time()
    view = sb3_vec_env(1, num_envs=4, seed=0, max_steps=30)
    twin = AmphibiousEnv(1, num_envs=4, seed=0, task="learnable", max_steps=30)
    assert (
        isinstance(view, VecEnv)
        and view.num_envs == 4
        and view.observation_space.shape == (env.OBS_DIM + 2,)
    )
    assert view.get_attr("max_steps") == [30] * 4 and view.get_attr("max_steps", indices=[2]) == [
        30
    ]
    assert view.env_is_wrapped(Monitor) == [False] * 4 and view.render_mode is None
    out = view.env_method(
        "step", np.zeros((4, 3))
    )  # called once on the batched env, its result per index
    assert (
        len(out) == 4
        and out[0] is out[3]
        and view.get_attr("totals")[0]["steps"].tolist() == [1] * 4
    )
    view.set_attr("note", "set once")
    assert view.get_attr("note", indices=[0, 3]) == ["set once"] * 2
    assert view.seed(5) == [5, 6, 7, 8]  # at the next reset
    np.testing.assert_array_equal(view.reset(), twin.reset(seed=5)[0])
    rng, ret, length, ends = (
        np.random.default_rng(5),
        np.zeros(4),
        np.zeros(4, int),
        {"terminated": 0, "truncated": 0},
    )
    for _ in range(150):
        action = rng.uniform(-1, 1, (4, 3)).astype(np.float32)
        obs, rewards, dones, infos = view.step(action)
        o, r, term, trunc, info = twin.step(action)
        np.testing.assert_array_equal(obs, o)
        np.testing.assert_array_equal(rewards, r)
        assert dones.tolist() == (term | trunc).tolist() and len(infos) == 4
        assert [i["TimeLimit.truncated"] for i in infos] == trunc.tolist()
        ret, length = ret + rewards, length + 1
        for i, d in enumerate(infos):
            if not dones[i]:
                assert set(d) == {"TimeLimit.truncated"}
                continue
            np.testing.assert_array_equal(d["terminal_observation"], info["final_obs"][i])
            assert (
                d["episode"]["r"] == round(ret[i], 6)
                and d["episode"]["l"] == length[i] == info["final"]["steps"][i]
            )
            assert (
                0 <= d["episode"]["t"] <= time.time() - made
                and d["is_success"] == info["final"]["success"][i]
            )
        ends["terminated"], ends["truncated"] = (
            ends["terminated"] + term.sum(),
            ends["truncated"] + trunc.sum(),
        )
        ret[dones], length[dones] = 0.0, 0
    assert ends["terminated"] > 4 and ends["truncated"] > 4


def test_sb3_ppo_trains_on_the_sb3_view_with_no_glue():
    """stable_baselines3.PPO("MlpPolicy", view) for one rollout (4 envs x 32 steps, a 30-step limit)
    and its update: SB3 bootstraps exactly the truncated steps' rewards, by gamma times its value of
    the "terminal_observation", and its ep_info_buffer holds every finished episode, with the return
    and length summed from the rewards it saw."""
    sb3 = pytest.importorskip(
        "stable_baselines3", reason="stable-baselines3 is optional (requirements.txt): for tests"
    )
    from gymnasium_env import sb3_vec_env

    rewards, bootstrap, episodes, ret, length = [], [], [], np.zeros(4), np.zeros(4, int)

    def watch(seen, _):
        """What PPO's rollout saw, step by step (its locals): the rewards, and the bootstrap due to
        each truncation."""
        r, dones, infos, policy = (
            seen["rewards"].copy(),
            seen["dones"],
            seen["infos"],
            seen["self"].policy,
        )
        rewards.append(r)
        bootstrap.append(np.zeros(4))
        for i in np.flatnonzero(dones & [d["TimeLimit.truncated"] for d in infos]):
            last = policy.obs_to_tensor(infos[i]["terminal_observation"])[0]
            bootstrap[-1][i] = seen["self"].gamma * policy.predict_values(last).item()
        ret[:], length[:] = ret + r, length + 1
        episodes.extend((round(ret[i], 6), length[i]) for i in np.flatnonzero(dones))
        ret[dones], length[dones] = 0.0, 0
        return True

    view = sb3_vec_env(1, num_envs=4, seed=0, max_steps=30)
    model = sb3.PPO("MlpPolicy", view, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=4 * 32, callback=watch)
    assert model.num_timesteps == 128 and model.rollout_buffer.rewards.shape == (32, 4)
    bootstrap = np.array(bootstrap)
    assert (bootstrap != 0).sum() >= 2  # truncations at step 30
    np.testing.assert_allclose(
        model.rollout_buffer.rewards, np.array(rewards) + bootstrap, rtol=1e-6, atol=1e-5
    )
    assert len(episodes) >= 4 and [(e["r"], e["l"]) for e in model.ep_info_buffer] == episodes
    assert len(model.ep_success_buffer) == len(episodes)


def test_the_sb3_bench_trains_sb3s_ppo_with_the_kits_settings_widths_and_maps():
    """bench --sb3 sets SB3's PPO as the kit's: Table 2's numbers, the networks' widths with ReLU
    (the policy 128, 128, 64; the value 128, 128), the env's shaping gamma, time limit and
    fresh maps; a changed setting reaches it."""
    pytest.importorskip(
        "stable_baselines3", reason="stable-baselines3 is optional (requirements.txt): for tests"
    )
    from gymnasium_env import sb3_ppo

    cfg = dataclasses.replace(ippo.Config(maps="fresh", max_steps=600), minibatch=512, seed=3)
    m = sb3_ppo(cfg)
    assert (m.n_steps, m.batch_size, m.n_epochs, m.gamma, m.gae_lambda, m.ent_coef) == (
        128,
        512,
        4,
        0.995,
        0.95,
        0.001,
    )
    assert (m.vf_coef, m.max_grad_norm, m.normalize_advantage, m.seed) == (0.5, 0.5, True, 3)
    assert m.clip_range(1.0) == 0.2 and m.learning_rate == 2.5e-4 and m.n_envs == 16
    pi = [x.out_features for x in m.policy.mlp_extractor.policy_net if hasattr(x, "out_features")]
    vf = [x.out_features for x in m.policy.mlp_extractor.value_net if hasattr(x, "out_features")]
    assert pi == [128, 128, 64] and vf == [128, 128]
    assert isinstance(m.policy.mlp_extractor.policy_net[1], torch.nn.ReLU)
    e = m.env.env
    assert (e.fresh, e.cfg.gamma, e.cfg.max_steps, e.obs_dim) == (True, 0.995, 600, 23)


def test_gymnasium_env_imports_without_stable_baselines3():
    """Only sb3_vec_env imports stable_baselines3: without it the Gymnasium adapter works, and
    sb3_vec_env says so."""
    pytest.importorskip(
        "gymnasium", reason="gymnasium is optional (requirements.txt): only the adapter needs it"
    )
    code = (
        "import sys; sys.modules['stable_baselines3'] = None\n"
        "import numpy as np, gymnasium_env\n"
        "envs = gymnasium_env.AmphibiousVectorEnv(1, num_envs=2, seed=0, "
        "autoreset_mode='NextStep')\n"
        "obs, r, *_ = envs.step(np.zeros((2, 3)))\n"
        "try:\n    gymnasium_env.sb3_vec_env(1, num_envs=2)\n"
        "except ImportError:\n    print('no sb3', obs.shape, r.shape)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=HERE, capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == f"no sb3 (2, {env.OBS_DIM + 2}) (2,)"


def test_env_py_runs_without_gymnasium():
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import numpy as np, env\n"
        "e = env.AmphibiousEnv(1, num_envs=2, seed=0, task='learnable')\n"
        "obs, r, *_ = e.step(np.zeros((2, 3)))\n"
        "try:\n    import gymnasium_env\n"
        "except ImportError:\n    print('no gymnasium', obs.shape, r.shape)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=HERE, capture_output=True, text=True, check=True
    ).stdout
    assert (
        out.strip() == f"no gymnasium (2, {env.OBS_DIM + 2}) (2,)"
    )  # the learnable task's goal offset after the state


# -- the paper maps ------------------------------------------------------------------------
@pytest.mark.parametrize("env_id, density", [(1, 0.03), (2, 0.04), (3, 0.05)])
def test_paper_maps_density_clear_zones_and_reachable_goal(env_id, density):
    m = make_map(env_id)
    assert density <= m.footprint().mean() <= density + 0.01
    assert len(m.walls) == (1 if env_id == 1 else 2)
    assert np.ptp(m.wall_height) > 0 or env_id == 1  # two walls, two heights
    for centre in (m.start, m.goal):  # 3 m clear zones
        ring = centre + np.stack(
            [3 * np.cos(a := np.linspace(0, 2 * np.pi, 64)), 3 * np.sin(a), 0 * a], -1
        )
        disc = centre + np.random.default_rng(0).uniform(-3, 3, (2000, 3)) * [1, 1, 0]
        disc = disc[np.linalg.norm(disc - centre, axis=1) <= 3]
        for z in (0.0, 1.0, 4.9):
            assert not m.occupied(np.vstack([ring, disc]) + [0, 0, z]).any()
    plan = plan_energy_optimal(m, 0.5)
    assert plan["path"] is not None and plan["flight_length"] > 0
    assert plan_energy_optimal(m, 0.5, ground_only=True)["path"] is None
    others = np.setdiff1d(np.arange(len(m.boxes)), m.walls)
    for w in m.walls:  # each wall alone cuts
        alone = Map(m.boxes[np.r_[others, w]], m.cylinders, [len(others)])
        assert plan_energy_optimal(alone, 0.5, ground_only=True)["path"] is None
    assert (
        plan_energy_optimal(Map(m.boxes[others], m.cylinders), 0.5, ground_only=True)["path"]
        is not None
    )


def test_unseen_maps_differ_and_keep_the_class():
    a, b = make_map(3, seed=11), make_map(3, seed=12)
    assert not np.array_equal(a.boxes, b.boxes)
    assert 0.05 <= a.footprint().mean() <= 0.06 and len(a.walls) == 2
    np.testing.assert_array_equal(make_map(3).boxes, make_map(3).boxes)


def test_the_maps_are_those_the_records_were_trained_on_and_the_kind_draw_is_rng_choices():
    """Every class's paper map and 40 maps of each use, digested: the maps of the committed
    records (made with rng.choice; plain float arithmetic, the same on every machine). The kind
    and shape draws are rng.choice's, draw for draw."""
    h = hashlib.sha256()
    for e in (1, 2, 3):
        for s in [None, *range(40), *range(1_000_000, 1_000_040), *range(20_000, 20_040)]:
            m = make_map(e, s)
            h.update(np.asarray(m.boxes, float).tobytes())
            h.update(np.asarray(m.cylinders, float).reshape(-1).tobytes())
    assert h.hexdigest() == "f04ddf0f31bd27d12606c554a9ac4e945d1b06852823220883957acb19285384"
    for seed in range(100):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(50):
            kind = env.KINDS[int(env.KIND_CDF.searchsorted(b.random(), side="right"))]
            assert a.choice(env.KINDS, p=env.ODDS) == kind
            assert a.choice(["L", "T", "U"]) == "LTU"[b.integers(3)]
        assert a.random() == b.random()  # the streams still aligned


# -- several maps in one vector of envs ------------------------------------------------------
def test_a_map_stack_casts_and_tests_each_point_on_its_own_map():
    """Rays and points on a stack of 6 maps, each tagged with its map: the same numbers as
    each map alone gives (the lists of other maps never leak in)."""
    tiny = Map(
        boxes=[BOX, [30, 0, 0, 30.5, 50, 1], [40, 0, 0, 40.5, 50, 2]], cylinders=[CYL], walls=[1, 2]
    )
    maps = [make_map(3, seed=env.MAP_SEEDS["train"][0] + k) for k in range(5)] + [tiny]
    stack, rng = env.MapStack(maps), np.random.default_rng(4)
    o, d = rng.uniform([0, 0, 0], [50, 50, 4], (400, 3)), rng.normal(size=(400, 11, 3))
    w, length = rng.integers(6, size=400), rng.uniform(0, 2, 400)
    lidar = stack.raycast(o[:, None], d, 10.0, w[:, None])
    sweep = stack.raycast(o, d[:, 0], length, w)
    for i in range(400):
        np.testing.assert_array_equal(
            lidar[i], maps[w[i]].raycast(o[i : i + 1, None], d[i : i + 1], 10.0)[0]
        )
        assert sweep[i] == maps[w[i]].raycast(o[i : i + 1], d[i : i + 1, 0], length[i])[0]
    assert (
        100 < (lidar < 10).sum() < lidar.size and (sweep < length).sum() > 5
    )  # rays hit, some not
    p = np.vstack([rng.uniform([0, 0, 0], [50, 50, 3], (3000, 3)), [[11, 11, 1]] * 6])
    wp = np.append(rng.integers(6, size=3000), np.arange(6))
    occ = stack.occupied(p, wp)
    np.testing.assert_array_equal(occ, [maps[k].occupied(q) for q, k in zip(p, wp, strict=True)])
    assert (
        occ[-6:].tolist() == [maps[k].occupied([11, 11, 1]) for k in range(6)] and occ[-1]
    )  # the tiny map's box
    with pytest.raises(ValueError, match="share their size"):
        env.MapStack([TINY_MAP, Map(size=(40, 40, 20))])


def test_a_map_stack_with_maps_replaced_casts_as_each_map_alone_and_grows_for_a_bigger_one():
    """A stack of 4 maps with its cell lists made, then maps 1 and 3 replaced (a fresh map's
    episode start), then map 0 by one with more boxes than a slot holds: each time rays and
    points give each map's own numbers, and the slots grew for the big map."""
    maps = [make_map(3, seed=env.MAP_SEEDS["train"][0] + k) for k in range(4)]
    stack, rng = env.MapStack(maps), np.random.default_rng(5)
    o, d = rng.uniform([0, 0, 0], [50, 50, 4], (300, 3)), rng.normal(size=(300, 11, 3))
    w, p = rng.integers(4, size=300), rng.uniform([0, 0, 0], [50, 50, 3], (2000, 3))
    wp = rng.integers(4, size=2000)

    def same_as_alone():
        lidar, sweep = (
            stack.raycast(o[:, None], d, 10.0, w[:, None]),
            stack.raycast(o, d[:, 0], 2.0, w),
        )
        for i in range(300):
            m = maps[w[i]]
            np.testing.assert_array_equal(
                lidar[i], m.raycast(o[i : i + 1, None], d[i : i + 1], 10.0)[0]
            )
            assert sweep[i] == m.raycast(o[i : i + 1], d[i : i + 1, 0], 2.0)[0]
        want = [maps[k].occupied(q) for q, k in zip(p, wp, strict=True)]
        np.testing.assert_array_equal(stack.occupied(p, wp), want)
        return (lidar < 10).sum()

    before = same_as_alone()
    maps[1], maps[3] = (make_map(2, seed=env.MAP_SEEDS["train"][0] + k) for k in (7, 8))
    stack.replace([1, 3], [maps[1], maps[3]])
    capacity = stack.capacity["box"]
    assert same_as_alone() != before
    walls = [[20, 0, 0, 20.5, 50, 1.0], [30, 0, 0, 30.5, 50, 1.5]]
    grid = [[x, y, 0, x + 1, y + 1, 2] for x in range(2, 48, 4) for y in range(2, 48, 8)]
    maps[0] = Map(boxes=walls + grid, walls=[0, 1])
    stack.replace([0], [maps[0]])
    assert len(maps[0].boxes) > capacity and stack.capacity["box"] >= len(maps[0].boxes)
    same_as_alone()


def test_envs_on_different_maps_collide_and_see_their_own_map():
    """Two maps that differ by one box 3 m ahead of the start: the env on the map with the
    box reads it and crashes into it, the env on the other drives on; with K maps env i
    starts on map i mod K, and later episodes draw their maps from all K."""
    box, empty = (
        Map(boxes=b, start=(10, 10, 0), goal=(40, 10, 0)) for b in ([[13, 9, 0, 14, 11, 5]], [])
    )
    e = AmphibiousEnv(3, num_envs=4, seed=0, maps=[box, empty])
    assert e.which.tolist() == [0, 1, 0, 1] and e.map is None
    lidar = e._observe()[:, parts(e.obs_layout)["lidar"]][:, ray(0)] * 10.0
    np.testing.assert_allclose(lidar, [3, 10, 3, 10], atol=1e-6)  # the front ray
    for _ in range(3):  # to the box's face, x = 13
        _, _, term, _, info = e.step(np.tile([1.0, 0.0, 0.0], (4, 1)))
        assert not term.any()
    _, _, term, _, info = e.step(np.tile([1.0, 0.0, 0.0], (4, 1)))  # the fourth metre enters it
    assert term.tolist() == [True, False, True, False] and info["final"]["collision"][0]
    many = AmphibiousEnv(3, num_envs=2, seed=1, maps=4, task="learnable")
    seen, rng = set(), np.random.default_rng(0)
    for _ in range(300):
        _, _, _, _, info = many.step(rng.uniform(-1, 1, (2, 3)))
        seen |= set(many.which[info["done"]].tolist())  # the maps of the new episodes
    assert seen == {0, 1, 2, 3} and [m.name for m in many.pool] == [
        f"env3-seed{env.MAP_SEEDS['train'][0] + k}" for k in range(4)
    ]
    many.reset(seed=3)
    assert many.which.tolist() == [0, 1]  # a reset starts over: env i on map i mod K
    one = AmphibiousEnv(many.pool[2], num_envs=1, seed=0)  # each env's LiDAR is its own map's
    i = int(np.flatnonzero(many.which == 2)[0]) if (many.which == 2).any() else None
    if i is not None:
        np.testing.assert_array_equal(
            many.lidar(many.pos[i : i + 1], many.heading[i : i + 1], many.which[i : i + 1]),
            one.lidar(many.pos[i : i + 1], many.heading[i : i + 1]),
        )


def test_each_env_is_paid_by_its_own_maps_walls():
    """Two maps whose wall lies 5 m and 20 m ahead of the start: the same step earns on
    each what the env on that map alone earns (the traversal bell only before a near wall)."""
    a, b = (
        Map(boxes=[[x, 0, 0, x + 0.5, 50, 1.0]], walls=[0], start=(10, 25, 0), goal=(45, 25, 0))
        for x in (15, 30)
    )
    both = AmphibiousEnv(3, num_envs=2, maps=[a, b])
    step = np.array([[0.5, 0.0, 0.3]])
    r = both.step(np.repeat(step, 2, 0))[1]
    alone = [AmphibiousEnv(m, num_envs=1).step(step)[1][0] for m in (a, b)]
    np.testing.assert_array_equal(r, alone)
    assert r[0] - r[1] > 1.0  # beta * the bell, before a's wall


def test_fresh_maps_are_drawn_at_every_episode_from_the_training_seeds():
    e = AmphibiousEnv(1, num_envs=3, seed=0, maps="fresh")
    names = [m.name for m in e.pool]
    lo, hi = env.MAP_SEEDS["train"]
    assert len(set(names)) == 3 and all(lo <= int(n.split("seed")[1]) < hi for n in names)
    before = list(e.pool)
    e.pos[1] = [60.0, 5.0, 0.0]  # env 1 off the map: its episode ends
    _, _, term, _, _ = e.step(np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 0]]))
    assert term.tolist() == [False, True, False]
    assert e.pool[0] is before[0] and e.pool[2] is before[2] and e.pool[1] is not before[1]
    assert e.stack.maps == e.pool and set(env.MAP_SEEDS.values()) == {
        (lo, hi),
        (10_000, 20_000),
        (20_000, 30_000),
    }
    with pytest.raises(ValueError, match="maps must be"):
        AmphibiousEnv(TINY_MAP, num_envs=2, maps="fresh")
    with pytest.raises(ValueError, match="maps must be"):
        AmphibiousEnv(3, num_envs=2, maps=0)


# -- the energy-optimal planner --------------------------------------------------------------
def test_planner_on_an_open_map_drives_the_diagonal():
    plan = plan_energy_optimal(Map(), 0.5)
    assert plan["length"] == pytest.approx(40 * math.sqrt(2))
    assert (
        plan["energy_J"] == pytest.approx(46.4 * 40 * math.sqrt(2)) and plan["flight_length"] == 0
    )


def test_planner_hops_a_wall_at_the_cost_the_model_gives():
    """Over a 1.5 m wall on a 0.5 m lattice, by hand: drive to x = 19.5, climb 1.5 m,
    one diagonal step to (20, 2), 0.5 m over the top, one diagonal step down to
    (21, 1.5), descend 1.5 m, drive on: 38.5 m driven, 3 + 0.5 + 2 x 0.707 m flown."""
    plan = plan_energy_optimal(WALL, 0.5)
    flight, ground = 3.5 + math.sqrt(2) / 2 * 2, 38.5
    assert plan["flight_length"] == pytest.approx(flight)
    assert plan["ground_length"] == pytest.approx(ground)
    assert plan["energy_J"] == pytest.approx(46.4 * ground + 270.3 * flight)  # 3114.7 J
    e, length, _ = env.segment_energy(plan["path"][:-1], plan["path"][1:])
    assert plan["energy_J"] == pytest.approx(e.sum()) and plan["length"] == pytest.approx(
        length.sum()
    )


class Heading(torch.nn.Module):
    """A policy that always drives north-east, with the actors' interface."""

    state_size = 0

    def forward(self, obs, state):
        return torch.tensor([[0.7, 0.7, 0.0]]).expand(len(obs), 3), None, state


def test_each_evaluation_episode_is_measured_against_its_own_optimum():
    """On the open map, 4 episodes with start and goal jittered by 1.5 m: each episode's optimum is
    the octile ground distance between its start's and its goal's 0.5 m lattice points times 46.4
    J/m, and its ratio the episode's energy over that; the summary's ratio is the mean over the
    successful episodes (none here)."""
    e = AmphibiousEnv(Map(), num_envs=4, seed=0, start_jitter=1.5, goal_jitter=1.5, max_steps=30)
    ev = ippo.evaluate(Heading(), e, 7, "cpu", planner_resolution=0.5)
    e.reset(seed=7)
    optima = []
    for ep, start, goal in zip(ev["episodes"], e.pos, e.goal, strict=True):
        d = np.abs(np.round(goal[:2] / 0.5) - np.round(start[:2] / 0.5))
        optima.append(46.4 * 0.5 * (d.max() - d.min() + math.sqrt(2) * d.min()))
        assert ep["path"][0] == pytest.approx(start.tolist(), abs=1e-3) and ep[
            "goal"
        ] == pytest.approx(goal.tolist(), abs=1e-3)
        assert ep["energy_ratio"] == pytest.approx(ep["energy_J"] / ep["optimum_J"])
    assert [ep["optimum_J"] for ep in ev["episodes"]] == pytest.approx(optima, rel=1e-6)
    assert np.ptp(optima) > 10 and ev["summary"]["success_mean_energy_ratio"] is None
    assert (
        "optimum_J" not in ippo.evaluate(Heading(), e, 7, "cpu")["episodes"][0]
    )  # planner_resolution 0: not planned


def test_optima_kept_between_runs_are_the_planners_and_are_read_back_unplanned(
    tmp_path, monkeypatch
):
    """planner.optimum_energy with a cache folder (reproduce.sh's IPPO_OPTIMA_CACHE): the
    planner's energy, one file per optimum; a start and goal on the same lattice points read it
    back without planning; another resolution or map plans anew; an evaluation with the cache
    set gives the same optima as one without."""
    import planner

    m, cfg = make_map(1), env.EnvConfig()
    first = planner.optimum_energy(m, 0.5, (5.2, 5.1, 0), (44.9, 45.2, 0), cfg, cache=tmp_path)
    assert first == plan_energy_optimal(m, 0.5, (5.2, 5.1, 0), (44.9, 45.2, 0), cfg=cfg)["energy_J"]
    assert [p.suffix for p in tmp_path.iterdir()] == [".json"]
    planned = []
    monkeypatch.setattr(
        planner, "plan_energy_optimal", lambda *a, **k: planned.append(a) or {"energy_J": -1.0}
    )
    assert planner.optimum_energy(m, 0.5, (5, 5, 0), (45, 45, 0), cfg, cache=tmp_path) == first
    assert planned == []  # the same lattice points: read back
    assert planner.optimum_energy(m, 1.0, (5, 5, 0), (45, 45, 0), cfg, cache=tmp_path) == -1.0
    assert planner.optimum_energy(make_map(2), 0.5, (5, 5, 0), (45, 45, 0), cfg, tmp_path) == -1.0
    assert len(planned) == 2 and len(list(tmp_path.iterdir())) == 3
    monkeypatch.undo()
    e = AmphibiousEnv(Map(), num_envs=3, seed=0, start_jitter=1.5, goal_jitter=1.5, max_steps=20)
    plain = ippo.evaluate(Heading(), e, 7, "cpu", planner_resolution=0.5)["episodes"]
    monkeypatch.setenv("IPPO_OPTIMA_CACHE", str(tmp_path / "runs"))
    for _ in range(2):  # planned and kept, then read back
        kept = ippo.evaluate(Heading(), e, 7, "cpu", planner_resolution=0.5)["episodes"]
        assert [k["optimum_J"] for k in kept] == [p["optimum_J"] for p in plain]
    assert len(list((tmp_path / "runs").iterdir())) == 3


@pytest.mark.parametrize("env_id", [1, 3])
def test_planner_path_is_collision_free_and_costed_by_the_model(env_id):
    m = make_map(env_id)
    plan = plan_energy_optimal(m, 0.5)
    p = plan["path"]
    seg = p[1:] - p[:-1]
    length = np.linalg.norm(seg, axis=1)
    free = m.raycast(p[:-1], seg, length)
    np.testing.assert_allclose(free, length)  # no segment hits anything
    assert not m.occupied(p).any()
    energy = sum(
        length[i] * (270.3 if max(p[i, 2], p[i + 1, 2]) > 0.2 else 46.4) for i in range(len(seg))
    )
    assert plan["energy_J"] == pytest.approx(energy)
    # A bound by hand: no path is shorter than the straight line, and every path climbs
    # above the tallest wall and comes down again, so flies at least twice its height.
    assert plan["energy_J"] >= 46.4 * 40 * math.sqrt(2) + (270.3 - 46.4) * 2 * m.wall_height.max()
