"""Tests of the kit, each an executable example with numbers: `python -m pytest -q`
(`FAST=1` leaves out the end-to-end runs; `python .ci/mutants.py` checks that the fast
suite fails on each of a table of one-line bugs).

Part 1 checks env.py (geometry, physics, energy, reward, autoreset, tasks, the Gymnasium
adapter, maps, planner); part 2
ippo.py (a stub env through the real rollout into GAE and DDPG's buffer, the OU draws and
the OU policy gradient, the clipped loss, the GRU replay, attention, DDPG, seeding, whole
runs); part 3 the grid, the statistics and the report. runs.py's records and checks: test_runs.py.
"""

import copy
import csv
import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import env
import experiments
import ippo
from env import AmphibiousEnv, Map, make_map
from planner import plan_energy_optimal
from runs import check_config, cpu_signature, kernel_family  # (a test's `runs` is a folder)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "results" / "study"))
import study  # noqa: E402  (the learning study's tools, results/study/study.py)

# isort: split
# study before energy_levers: energy_levers puts the kit that a linked results/ resolves to first
# on sys.path, study the kit as reached (.ci/mutants.py's copies link results/)
import energy_levers  # noqa: E402  (the study's section 21: levers towards the energy optimum)

# The end-to-end runs (real training, a minute and a half for the smoke profile) and the tests of
# whole processes (signals, leftovers); `FAST=1 python -m pytest -q` leaves them out: the fast
# suite, which .ci/mutants.py runs against each of its one-line bugs.
end_to_end = pytest.mark.skipif(
    os.environ.get("FAST") == "1", reason="an end-to-end run (FAST=1 skips it)"
)

# --------------------------------------------------------------------------------------
# Part 1: env.py
# --------------------------------------------------------------------------------------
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
    """§4.1.1: position 3, velocity 3, goal (dx, dy, dz, D) 4 and 11 LiDAR distances, 21 inputs, the
    rays in the order of env.py's comment. The one test of the paper's ray count: the others read
    the layout (env.STATE, obs_layout), so another LIDAR_ANGLES changes this test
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


@end_to_end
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


def test_next_step_autoreset_returns_the_last_observation_then_the_new_start_and_ignores_that_action():  # noqa: E501 (the test's name)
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


def test_gymnasiums_normalize_observation_and_record_episode_statistics_wrap_the_next_step_adapter():  # noqa: E501 (the test's name)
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


# --------------------------------------------------------------------------------------
# Part 2: ippo.py
# --------------------------------------------------------------------------------------
PY = sys.executable
PER_SEED = sum(
    len(x.maps) for x in experiments.GRID.values()
)  # the grid's runs per seed (15 for the paper's)


def tiny_env_fn(cfg, m, **kw):
    """An env factory on map m; evaluation envs get the evaluation's start and goal jitter."""

    def env_fn(n, seed, evaluation):
        j = cfg.eval_jitter if evaluation else 0.0
        return AmphibiousEnv(
            env_id=m,
            num_envs=n,
            seed=seed,
            gamma=cfg.gamma,
            start_jitter=j,
            goal_jitter=j,
            max_steps=cfg.max_steps,
            **kw,
        )

    return env_fn


# -- a stub env through the real rollout: what GAE, the OU likelihood and DDPG's buffer see --
class StubEnv:
    """The trainer's env interface with observations that encode (env, episode, step):
    obs = (i / num_envs, episode of env i, step in it, 1), independent of the actions. Env i's
    episodes last lengths[i % len] steps; even episodes end terminated, odd ones truncated (the time
    limit). The reward is the first action component (reward= "action"), its square ("square") or
    100 i + 10 episode + step ("code")."""

    obs_dim, act_dim = 4, 3

    def __init__(self, num_envs, lengths=(8,), reward="action", truncate_odd=True):
        self.num_envs, self.reward, self.truncate_odd = num_envs, reward, truncate_odd
        self.lengths = np.resize(np.asarray(lengths), num_envs)

    def observe(self):
        i = np.arange(self.num_envs) / self.num_envs
        return np.column_stack([i, self.episode, self.t, np.ones(self.num_envs)]).astype(np.float32)

    def reset(self, seed=None):
        self.t, self.episode, self.ret = (
            np.zeros(self.num_envs, int),
            np.zeros(self.num_envs, int),
            np.zeros(self.num_envs),
        )
        return self.observe(), {}

    def step(self, actions):
        a = np.asarray(actions, float)
        r = (
            a[:, 0]
            if self.reward == "action"
            else a[:, 0] ** 2
            if self.reward == "square"
            else 100.0 * np.arange(self.num_envs) + 10.0 * self.episode + self.t
        )
        self.t += 1
        self.ret += r
        end = self.t >= self.lengths
        truncated = end & (self.episode % 2 == 1) & self.truncate_odd
        terminated = end & ~truncated
        final_obs = self.observe()
        zeros = np.zeros(self.num_envs)
        final = dict(
            {k: zeros for k in ippo.METRICS},
            position=np.zeros((self.num_envs, 3)),
            **{"return": self.ret.copy(), "steps": self.t.astype(float), "success": terminated},
        )
        self.t[end], self.ret[end] = 0, 0.0
        self.episode[end] += 1
        return (
            self.observe(),
            r,
            terminated,
            truncated,
            dict(done=end, final_obs=final_obs, final=final),
        )


def test_evaluation_acts_on_the_policy_mean_and_reads_each_episode_once():
    """evaluate on stub episodes of 3-5 steps (reward: the first action component), with a policy
    whose std is large (e^0.5): each episode's return is the sum of the actor's means over that
    episode's own observations, for the feed-forward and the GRU policy
    (its state carried from step to step, never reset)."""
    for gru in (False, True):
        torch.manual_seed(0)
        actor = ippo.Actor(4, 3, ippo.Config(gru=gru, log_std_init=0.5))
        envs, step = StubEnv(3, lengths=(3, 4, 5)), StubEnv.step
        envs.step = lambda a, envs=envs, step=step: (
            lambda out: out[:4] + (dict(out[4], position=np.zeros((3, 3))),)
        )(step(envs, a))
        ev = ippo.evaluate(actor, envs, 0, "cpu")
        obs, state, want = (
            StubEnv(3, lengths=(3, 4, 5)).reset()[0],
            torch.zeros(3, actor.state_size),
            np.zeros(3),
        )
        with torch.no_grad():
            for t in range(5):  # the stub's observations do not depend on the actions
                mean, std, state = actor(torch.as_tensor(obs), state)
                want += np.where(t < envs.lengths, mean[:, 0].numpy(), 0.0)
                obs[:, 2] += 1
        assert std.min() > 1.5 and [e["steps"] for e in ev["episodes"]] == [3, 4, 5]
        assert [e["return"] for e in ev["episodes"]] == pytest.approx(want.tolist(), rel=1e-5)


class CodeValue(torch.nn.Module):
    """A critic with a known value: V(s) = 0.5 step + 0.1 episode - 0.6 (env / 3) of the
    stub's observation."""

    def forward(self, obs):
        return 0.5 * obs[..., 2] + 0.1 * obs[..., 1] - 0.6 * obs[..., 0]


def stub_agent(cfg, envs, seed=0):
    torch.manual_seed(seed)
    return ippo.PPOAgent(cfg, envs, np.random.default_rng(seed), torch.device("cpu"), env_seed=seed)


def test_rollout_feeds_gae_the_episodes_as_they_happened():
    """Three stub envs with episodes of 4, 5 and 6 steps, terminated and truncated in turn, two
    rollouts of 11 steps (episodes cross the rollout's end): the stored observations, episode
    starts, final observations of truncated steps, rewards and the previous step's observation and
    action are those of the episodes, and GAE's advantages equal a reference computed episode by
    episode from the encoded (env, episode, step)."""
    cfg = ippo.Config(
        num_envs=3, rollout=11, gamma=0.9, gae_lambda=0.8, reward_scale=0.01, progress=False
    )
    envs = StubEnv(3, lengths=(4, 5, 6), reward="code")
    agent = stub_agent(cfg, envs)
    agent.critic = CodeValue()
    V = lambda env_i, ep, step: 0.5 * step + 0.1 * ep - 0.2 * env_i
    last_act = None  # the previous rollout's last actions
    for k in range(2):
        buf = agent.rollout(ippo.RunLog(cfg))
        out = agent.advantages(buf)
        for i, L in enumerate((4, 5, 6)):
            for t in range(11):
                n = 11 * k + t  # the env's step count since reset
                ep, step = n // L, n % L
                code = lambda ep, step, i=i: pytest.approx([i / 3, ep, step])
                assert buf["obs"][t, i, :3].tolist() == code(ep, step)
                assert buf["start"][t, i] == (step == 0)
                assert buf["reward"][t, i] == pytest.approx(0.01 * (100 * i + 10 * ep + step))
                assert buf["terminated"][t, i] == (step == L - 1 and ep % 2 == 0)
                assert buf["truncated"][t, i] == (step == L - 1 and ep % 2 == 1)
                if buf["truncated"][t, i]:
                    assert buf["final_obs"][t, i, :3].tolist() == code(ep, L)
                if n > 0:  # the step before, across the rollouts' seam too
                    assert buf["prev_obs"][t, i, :3].tolist() == code((n - 1) // L, (n - 1) % L)
                    prev_act = buf["act"][t - 1, i] if t else last_act[i]
                    np.testing.assert_array_equal(buf["prev_act"][t, i], prev_act)
                # the reference: the TD errors of this episode's remaining steps within the rollout
                # (an episode that runs on past the rollout's end bootstraps with V of its next
                # state)
                adv, weight = 0.0, 1.0
                for u in range(t, 11):
                    m = 11 * k + u
                    e2, s2 = m // L, m % L
                    if e2 != ep:
                        break
                    if s2 == L - 1:  # the episode's last step
                        nxt = 0.0 if ep % 2 == 0 else V(i, ep, L)
                    else:
                        nxt = V(i, ep, s2 + 1)
                    delta = 0.01 * (100 * i + 10 * ep + s2) + 0.9 * nxt - V(i, ep, s2)
                    adv += weight * delta
                    weight *= 0.9 * 0.8
                    if s2 == L - 1:
                        break
                assert out["adv"][t, i].item() == pytest.approx(adv, abs=1e-5), (k, i, t)
        last_act = buf["act"][-1].copy()


# -- GAE (Eq. 5's advantage) and the loss of Eq. 4-7 ----------------------------------
def test_gae_matches_hand_unrolled_sum_with_termination_and_truncation():
    g, lam = 0.9, 0.8
    r = np.array([[1.0, 0.5], [2.0, -1.0], [3.0, 0.0], [4.0, 2.0]])
    v = np.array([[0.5, 0.1], [1.5, 0.2], [2.5, 0.3], [3.5, 0.4]])
    term = np.zeros((4, 2), bool)
    trunc = np.zeros((4, 2), bool)
    term[1, 0] = True  # env 0 terminates at t=1: nothing after it
    trunc[2, 0] = True  # env 0 is truncated at t=2: bootstrap V(final_obs) = 7
    trunc[1, 1] = True  # env 1 is truncated at t=1: V(final_obs) = -2
    final = np.zeros((4, 2))
    final[2, 0], final[1, 1] = 7.0, -2.0
    last = np.array([10.0, 20.0])
    adv, ret = ippo.gae(r, v, term, trunc, final, last, g, lam)
    # env 0, unrolled by hand
    d3 = 4.0 + g * 10.0 - 3.5
    d2 = 3.0 + g * 7.0 - 2.5
    d1 = 2.0 + 0.0 - 1.5
    d0 = 1.0 + g * 1.5 - 0.5
    want0 = [d0 + g * lam * d1, d1, d2, d3]
    # env 1
    e3 = 2.0 + g * 20.0 - 0.4
    e2 = 0.0 + g * 0.4 - 0.3
    e1 = -1.0 + g * (-2.0) - 0.2
    e0 = 0.5 + g * 0.2 - 0.1
    want1 = [e0 + g * lam * e1, e1, e2 + g * lam * e3, e3]
    assert np.allclose(adv[:, 0], want0) and np.allclose(adv[:, 1], want1)
    assert np.allclose(ret, adv + v)


def test_clipped_loss_on_hand_made_batch():
    ratio = torch.tensor([1.5, 0.5, 1.0, 1.1])
    old = torch.zeros(4)
    adv = torch.tensor([1.0, 1.0, -1.0, -2.0])
    value, target = torch.tensor([0.0, 1.0, 2.0, 3.0]), torch.ones(4)
    loss, parts = ippo.ppo_loss(ratio.log(), old, adv, value, target, torch.ones(4), 0.2, 0.5, 0.01)
    # min(r A, clip(r) A): 1.2, 0.5, -1.0, -2.2 -> mean -0.375; MSE 1.5; entropy 1
    assert parts["l_clip"] == pytest.approx(-0.375, abs=1e-6)
    assert parts["l_value"] == pytest.approx(1.5, abs=1e-6)
    assert loss.item() == pytest.approx(0.375 + 0.5 * 1.5 - 0.01, abs=1e-6)


# -- OU process (Eq. 26) ----------------------------------------------------------------
def test_ou_step_and_unit_stationary_variance_and_autocorrelation():
    assert ippo.ou_step(1.0, 0.5, theta=0.15, sigma=0.2, dt=1.0) == pytest.approx(
        1.0 - 0.15 + 0.2 * 0.5
    )
    cfg = ippo.Config(ou_theta=0.15, ou_sigma=0.7, ou_dt=1.0)
    noise = ippo.OUNoise((2000, 1), cfg, np.random.default_rng(0))
    xs = np.stack([noise()[:, 0] for _ in range(1000)])  # (time, processes)
    assert xs.var() == pytest.approx(1.0, abs=0.02)
    lag1 = (xs[1:] * xs[:-1]).mean() / (xs**2).mean()
    assert lag1 == pytest.approx(1 - 0.15 * 1.0, abs=0.01)
    noise.reset(np.ones(2000, bool))  # restart from the stationary law
    assert noise.x.std() / noise.std == pytest.approx(1.0, abs=0.05)


# -- GRU policy: replayed log-probs equal the ones recorded while acting --------------------
def test_gru_cell_is_eq_21_to_24_with_the_reset_gate_before_the_candidates_weights():
    """r = sigmoid(W_r [h, x] + b_r), z = sigmoid(W_z [h, x] + b_z),
    h~ = tanh(W_h [r * h, x] + b_h), h' = z * h~ + (1 - z) * h, written out with the cell's own
    weights."""
    torch.manual_seed(0)
    cell = ippo.GRUCell(3, 4)
    x, h = torch.randn(5, 3), torch.randn(5, 4)
    Wx, bx, Wh, Wc = cell.x_part.weight, cell.x_part.bias, cell.h_rz.weight, cell.h_cand.weight
    with torch.no_grad():
        r = torch.sigmoid(x @ Wx[:4].T + bx[:4] + h @ Wh[:4].T)  # Eq. 21
        z = torch.sigmoid(x @ Wx[4:8].T + bx[4:8] + h @ Wh[4:].T)  # Eq. 22
        cand = torch.tanh(x @ Wx[8:].T + bx[8:] + (r * h) @ Wc.T)  # Eq. 23
        want = z * cand + (1 - z) * h  # Eq. 24
        out, state = cell(cell.x_part(x), h)
        assert torch.allclose(out, want, atol=1e-6) and torch.equal(
            out, state
        )  # the GRU's state is its output


@pytest.mark.parametrize("likelihood", ["marginal", "stored", "recomputed"])
@pytest.mark.parametrize("gru", [True, False])
def test_replayed_logp_equals_acting_logp_after_an_update_with_episode_starts_inside_chunks(
    likelihood, gru
):
    """Rollout, update, rollout: the second rollout (its first steps continue episodes of the first,
    acted on with the parameters before the update) replayed at the start of its update gives the
    log-probs recorded while acting, ratio 1, under each OU likelihood: the GRU's chunks start from
    their stored hidden state, and the recomputed likelihood takes the previous rollout's last
    draw as stored."""
    cfg = ippo.Config(
        gru=gru,
        ou=True,
        progress=False,
        num_envs=4,
        rollout=32,
        chunk=16,
        max_steps=7,
        minibatch=32,
        episodes=10**6,
        ou_likelihood=likelihood,
        lr=1e-2,
    )
    torch.manual_seed(0)
    envs = tiny_env_fn(cfg, Map(start=(5, 5, 0), goal=(30, 5, 0)))(cfg.num_envs, 0, False)
    agent = ippo.PPOAgent(cfg, envs, np.random.default_rng(0), torch.device("cpu"))
    with torch.no_grad():  # a policy whose mean depends strongly on the hidden state
        agent.actor.mean_head[2].weight.mul_(300.0)
    before = copy.deepcopy(agent.actor.state_dict())
    agent.update(agent.advantages(agent.rollout(ippo.RunLog(cfg))))
    assert not torch.equal(before["mean_head.2.bias"], agent.actor.state_dict()["mean_head.2.bias"])
    buf = agent.advantages(agent.rollout(ippo.RunLog(cfg)))
    assert buf["start"][0].min() == 0  # an episode runs on across the rollouts' seam
    if not gru:
        with torch.no_grad():
            worst = max(
                (agent.evaluate_actions(mb)[0] - mb["logp"].reshape(-1)).abs().max().item()
                for mb in agent.minibatches(buf)
            )
        assert worst < 5e-5  # float32 rounding of log-probs of a few hundred
        return
    assert 0 < buf["start"][1:].sum() and (
        buf["start"].reshape(2, 16, 4)[:, 1:].sum() > 0
    )  # starts inside chunks
    n, worst, worst_no_reset = 0, 0.0, 0.0
    for mb in agent.minibatches(buf):
        with torch.no_grad():
            logp, _, _ = agent.evaluate_actions(mb)
            worst = max(worst, (logp - mb["logp"].reshape(-1)).abs().max().item())
            mean, std = agent.actor.forward_sequence(
                mb["obs"], mb["state0"], torch.zeros_like(mb["start"])
            )
            wrong = ippo.gaussian_logp(mb["act"], mean, std).reshape(-1)
            worst_no_reset = max(
                worst_no_reset, (wrong - mb["logp"].reshape(-1)).abs().max().item()
            )
        n += logp.numel()
    assert n == 32 * 4
    assert worst < 1e-5
    assert worst_no_reset > 1e-2  # the check is sharp: forgetting the resets is caught


def test_rollout_ou_draws_restart_at_episode_starts_and_the_logp_conditions_on_the_previous_draw():
    """The draws n_t = (a_t - mean(s_t)) / std(s_t) of a PPO rollout with OU noise (theta 0.3, rho
    0.7) on stub episodes of 5-9 steps: unit variance, lag-1 correlation rho within an episode and 0
    across an episode start (the noise restarts), and each recorded log-prob is the law of a_t given
    the previous draw n_{t-1}."""
    cfg = ippo.Config(ou=True, ou_theta=0.3, num_envs=256, rollout=64, progress=False)
    envs = StubEnv(256, lengths=(5, 6, 7, 9))
    agent = stub_agent(cfg, envs)
    buf = agent.rollout(ippo.RunLog(cfg))
    with torch.no_grad():
        mean, std, _ = agent.actor(torch.as_tensor(buf["obs"]))
        n = ((torch.as_tensor(buf["act"]) - mean) / std).numpy()
        m, sd = ippo.ou_conditional(
            mean[1:], std[1:], torch.as_tensor(n[:-1]), torch.as_tensor(buf["start"][1:]), 0.7
        )
        logp = ippo.gaussian_logp(torch.as_tensor(buf["act"][1:]), m, sd).numpy()
    np.testing.assert_allclose(buf["logp"][1:], logp, atol=1e-4)
    start = buf["start"][1:] > 0
    corr = lambda sel: np.corrcoef(n[1:][sel].ravel(), n[:-1][sel].ravel())[0, 1]
    assert n.var() == pytest.approx(1.0, abs=0.03)
    assert corr(~start) == pytest.approx(0.7, abs=0.02)
    assert abs(corr(start)) < 0.05
    np.testing.assert_allclose(buf["n_prev"][1:][~start], n[:-1][~start], atol=1e-4)


def ou_surrogate_gradient(likelihood, gru, T=8, N=8192, of="mean", rollout=None):
    """A toy where the answer is known: stub episodes of T steps whose states ignore the actions, OU
    noise with rho = 0.5, a critic that says 0, gamma = lambda = 1 (advantages are the rewards to go
    within the rollout). Returns the policy-gradient estimate,
    T x d(surrogate of Eq. 5)/d(parameter) at ratio 1 over N episodes, and the exact value:
    - of="mean": reward a_t[0], the parameter the bias b of the mean head's first output:
      J = sum_t mean_t[0], dJ/db = T exactly;
    - of="std": reward a_t[0]^2, the bias c of the std head's first output:
      J = sum_t (mean_t^2 + std_t^2), dJ/dc = 2 sum_t std_t^2, std_t of the stub's states.
    rollout=T/2 splits each episode between two rollouts and returns the second's estimate, where
    the step before the rollout belongs to the first (exact: the second half's share). The GRU
    replays chunks of 2 steps, so chunks start mid-episode too."""
    L = rollout or T
    cfg = ippo.Config(
        ou=True,
        gru=gru,
        ou_theta=0.5,
        num_envs=N,
        rollout=L,
        chunk=2,
        minibatch=L * N,
        gamma=1.0,
        gae_lambda=1.0,
        reward_scale=1.0,
        norm_adv=False,
        ou_likelihood=likelihood,
        episodes=10**9,
        progress=False,
    )
    agent = stub_agent(
        cfg,
        StubEnv(N, lengths=(T,), truncate_odd=False, reward="action" if of == "mean" else "square"),
    )
    with torch.no_grad():
        agent.critic.net[-1].weight.zero_()
        agent.critic.net[-1].bias.zero_()
    head = agent.actor.mean_head if of == "mean" else agent.actor.std_head
    for _ in range(T // L):
        buf = agent.advantages(agent.rollout(ippo.RunLog(cfg)))
    mb = next(agent.minibatches(buf))
    logp, entropy, value = agent.evaluate_actions(mb)
    loss, _ = ippo.ppo_loss(
        logp,
        mb["logp"].reshape(-1),
        mb["adv"].reshape(-1),
        value,
        mb["v_target"].reshape(-1),
        entropy,
        0.2,
        0.0,
        0.0,
    )
    estimate = L * torch.autograd.grad(-loss, head[2].bias)[0][0].item()
    if of == "mean":
        return estimate, float(L)
    with torch.no_grad():  # the std of each state of the rollout, as the policy acted
        if gru:
            _, std = agent.actor.forward_sequence(buf["obs"], buf["state"][0], buf["start"])
        else:
            _, std, _ = agent.actor(buf["obs"])
    return estimate, 2 * (std[..., 0] ** 2).sum(0).mean().item()


@pytest.mark.parametrize("gru", [False, True])
def test_ou_policy_gradient_is_unbiased_with_the_recomputed_draw(gru):
    """The policy gradient on the toys of ou_surrogate_gradient. Through the mean: T = 8 with
    n_{t-1} recomputed by the networks (the default); sum_t sum_{k < T - t} rho^k = 14.01 with the
    draw stored at acting time (and with the marginal law), which scores each step's innovation
    alone and overcounts the noise's correlation with the rewards to come. With each episode split
    between two rollouts, the second rollout's estimate is its half, 4: its first step conditions on
    the previous rollout's stored draw. Through the std: 2 sum_t std_t^2 (about 2.2) recomputed,
    about 2.8 stored. One estimate from 8,192 episodes spreads by about 0.09 (mean; 0.16 for the
    stored form) and 0.07 (std); the tolerances are 0.4, 0.6 and 0.25. The two mistakes these catch
    give: n_{t-1} recomputed at a rollout's first step gives 3.06 for the second half, the std's
    share of n_{t-1} held fixed 2.73 for 2.17."""
    rho, T = 0.5, 8
    estimate, exact = ou_surrogate_gradient("recomputed", gru)
    assert estimate == pytest.approx(exact, abs=0.4)
    estimate, exact = ou_surrogate_gradient("recomputed", gru, rollout=T // 2)
    assert exact == 4 and estimate == pytest.approx(exact, abs=0.4)
    estimate, exact = ou_surrogate_gradient("recomputed", gru, of="std")
    assert estimate == pytest.approx(exact, abs=0.25)
    if (
        not gru
    ):  # the test is sharp: the stored draw's gradients are off by far more than the tolerance
        estimate, _ = ou_surrogate_gradient("stored", gru)
        assert estimate == pytest.approx(
            sum(rho**k for t in range(T) for k in range(T - t)), abs=0.6
        )
        estimate, exact = ou_surrogate_gradient("stored", gru, of="std")
        assert estimate - exact > 0.35


def test_conditional_ou_likelihood_is_the_law_of_the_correlated_draw():
    """With n_t = rho n_{t-1} + sqrt(1 - rho^2) eps, a = mean + std n_t has, given n_{t-1},
    the density N(mean + std rho n_{t-1}, std sqrt(1 - rho^2)); at an episode start N(mean, std)."""
    rho, mean, std = 0.85, torch.tensor([[0.2, -0.1, 0.0]]), torch.tensor([[0.5, 0.4, 0.3]])
    n_prev = torch.tensor([[1.0, -2.0, 0.5]])
    m, s = ippo.ou_conditional(mean, std, n_prev, torch.tensor([0.0]), rho)
    np.testing.assert_allclose(
        m.numpy(), [[0.2 + 0.5 * 0.85, -0.1 - 0.4 * 1.7, 0.3 * 0.425]], rtol=1e-6
    )
    np.testing.assert_allclose(s.numpy(), std.numpy() * math.sqrt(1 - rho**2), rtol=1e-6)
    m0, s0 = ippo.ou_conditional(mean, std, n_prev, torch.tensor([1.0]), rho)
    assert torch.equal(m0, mean) and torch.equal(s0, std)
    # The kit's OU draws: n_t - rho n_{t-1} has mean 0 and spread sqrt(1 - rho^2).
    noise = ippo.OUNoise((1000, 3), ippo.Config(ou_theta=0.15), np.random.default_rng(0))
    n = np.stack([noise() for _ in range(200)])
    resid = n[1:] - rho * n[:-1]
    assert abs(resid.mean()) < 0.01 and resid.std() == pytest.approx(
        math.sqrt(1 - rho**2), rel=0.01
    )


# -- attention value network (Eq. 27-30) and DDPG's soft update --------------------------
def test_attention_value_batch_equals_one_sample_at_a_time():
    torch.manual_seed(0)
    critic = ippo.Critic(env.OBS_DIM, ippo.Config(attn=True), env.STATE)
    x = torch.rand(64, env.OBS_DIM) * 2 - 1
    with torch.no_grad():
        batch = critic(x)
        single = torch.stack([critic(x[i : i + 1])[0] for i in range(64)])
    assert batch.shape == (64,) and batch.std() > 1e-4
    assert torch.allclose(batch, single, atol=1e-6)


def test_attention_is_multi_head_attention_with_a_residual_on_per_token_embeddings():
    """Eq. 27-30 against torch.nn.MultiheadAttention with the critic's weights copied in (softmax
    over the keys, 1/sqrt(d_k) scale, heads side by side), and the whole value network against its
    hand composition: each token's own embedding (a change of one ray moves only that ray's token),
    X + attention(X), the output MLP."""
    torch.manual_seed(0)
    cfg = ippo.Config(attn=True)
    critic = ippo.Critic(env.OBS_DIM, cfg, env.STATE)
    mha = torch.nn.MultiheadAttention(cfg.attn_dim, cfg.attn_heads, bias=False, batch_first=True)
    with torch.no_grad():
        mha.in_proj_weight.copy_(critic.w_qkv.weight)
        mha.out_proj.weight.copy_(critic.w_o.weight)
        X = torch.randn(5, critic.n_tok, cfg.attn_dim)
        assert torch.allclose(
            critic.self_attention(X), mha(X, X, X, need_weights=False)[0], atol=1e-5
        )
        obs = torch.rand(5, env.OBS_DIM) * 2 - 1
        own = critic.embed.weight * critic.mask.T  # each token's block of weights
        critic.embed.weight.normal_()  # weights outside the blocks must not count
        critic.embed.weight.copy_(own + critic.embed.weight * (1 - critic.mask.T))
        tokens = lambda o: torch.relu(torch.nn.functional.linear(o, own, critic.embed.bias)).view(
            5, critic.n_tok, -1
        )
        T0 = tokens(obs)
        moved = obs.clone()
        moved[:, parts(env.STATE)["lidar"].start + 2] += 0.5  # the third LiDAR ray: token 3 + 2
        changed = (tokens(moved) - T0).abs().amax((0, 2)) > 0
        assert changed.tolist() == [i == 5 for i in range(critic.n_tok)]
        want = critic.out((T0 + mha(T0, T0, T0, need_weights=False)[0]).flatten(1)).squeeze(-1)
        assert torch.allclose(critic(obs), want, atol=1e-5)


def test_soft_update_on_known_tensors():
    src, tgt = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    with torch.no_grad():
        for p in src.parameters():
            p.fill_(1.0)
        for p in tgt.parameters():
            p.fill_(0.0)
    ippo.soft_update(tgt, src, 0.1)
    assert torch.allclose(tgt.weight, torch.full((2, 2), 0.1))
    ippo.soft_update(tgt, src, 0.1)
    assert torch.allclose(tgt.bias, torch.full((2,), 0.19))


def constant_q(c):
    """A DDPG critic Q(s, a) on 4 state and 2 action inputs whose output layer gives c
    whatever the input."""
    q = ippo.QCritic(4, 2, 8)
    with torch.no_grad():
        q.net[-1].weight.zero_()
        q.net[-1].bias.fill_(c)
    return q


def test_ddpg_update_trains_the_critic_on_the_target_and_the_actor_on_the_critic():
    """One ddpg_update: the critic loss is measured against the Bellman target of the target
    networks (a constant 3 here, so y = r + gamma 3), the actor's loss is the critic's value of its
    actions, both networks change, and with tau = 1 each target network becomes its own network."""
    torch.manual_seed(0)
    cfg = ippo.Config(algo="ddpg", tau=1.0, gamma=0.9)
    actor, critic = ippo.DDPGActor(4, 2, 8), ippo.QCritic(4, 2, 8)
    actor_t, critic_t = ippo.DDPGActor(4, 2, 8), constant_q(3.0)
    batch = (
        torch.rand(16, 4),
        torch.rand(16, 2) * 2 - 1,
        torch.rand(16),
        torch.rand(16, 4),
        torch.zeros(16),
    )
    s, a, r = batch[:3]
    with torch.no_grad():
        want_q = ((critic(s, a) - (r + 0.9 * 3.0)) ** 2).mean().item()
    before = [copy.deepcopy(m) for m in (actor, critic)]
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-2)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-2)
    stats = ippo.ddpg_update(batch, actor, critic, actor_t, critic_t, opt_a, opt_c, cfg)
    assert stats["q_loss"] == pytest.approx(want_q, rel=1e-5)
    with (
        torch.no_grad()
    ):  # the actor's loss: the critic (after its step) on the actor's actions before its step
        assert stats["actor_loss"] == pytest.approx(
            -critic(s, before[0](s)).mean().item(), rel=1e-5
        )
    for net, old in zip((actor, critic), before, strict=True):
        assert not torch.equal(net.net[0].weight, old.net[0].weight)
    for target, net in ((actor_t, actor), (critic_t, critic)):
        assert all(
            torch.allclose(t, n) for t, n in zip(target.parameters(), net.parameters(), strict=True)
        )


def test_twin_critics_each_learn_towards_the_smaller_target_q_and_the_actor_follows_the_first():
    """DDPG_TWIN (TD3's clipped double Q): the target takes the smaller of the two target critics (3
    and 1 here, so y = r + gamma 1), the critic loss is the sum of both critics' squared errors,
    both change, and the actor's loss is the first critic's value of its actions."""
    torch.manual_seed(0)
    cfg = ippo.Config(**ippo.VARIANTS["DDPG_TWIN"], tau=1.0, gamma=0.9)
    actor, critic, critic_t = (
        ippo.DDPGActor(4, 2, 8),
        ippo.QCritic(4, 2, 8, twin=True),
        ippo.QCritic(4, 2, 8, twin=True),
    )
    with torch.no_grad():
        for net, c in ((critic_t.net, 3.0), (critic_t.net2, 1.0)):
            net[-1].weight.zero_()
            net[-1].bias.fill_(c)
    batch = (
        torch.rand(16, 4),
        torch.rand(16, 2) * 2 - 1,
        torch.rand(16),
        torch.rand(16, 4),
        torch.zeros(16),
    )
    s, a, r = batch[:3]
    assert ippo.bellman_target(
        r, batch[4], batch[3], actor, critic_t, 0.9
    ).tolist() == pytest.approx((r + 0.9).tolist())
    assert critic(s, a).shape == (16,) and critic(s, a, both=True).shape == (2, 16)
    with torch.no_grad():
        want = sum(((q - (r + 0.9)) ** 2).mean().item() for q in critic(s, a, both=True))
    before, actor_before = copy.deepcopy(critic), copy.deepcopy(actor)
    opts = (
        torch.optim.Adam(actor.parameters(), lr=1e-2),
        torch.optim.Adam(critic.parameters(), lr=1e-2),
    )
    stats = ippo.ddpg_update(batch, actor, critic, copy.deepcopy(actor), critic_t, *opts, cfg)
    assert stats["q_loss"] == pytest.approx(want, rel=1e-5)
    with torch.no_grad():
        assert stats["actor_loss"] == pytest.approx(
            -critic(s, actor_before(s)).mean().item(), rel=1e-5
        )
    for new, old in ((critic.net, before.net), (critic.net2, before.net2)):
        assert not torch.equal(new[0].weight, old[0].weight)
    assert (
        ippo.variant_name(cfg) == "DDPG_TWIN"
        and ippo.variant_name(ippo.Config(algo="ddpg")) == "DDPG"
    )


def test_the_selected_policy_is_the_best_selection_evaluation_and_its_record_reevaluates(
    tmp_path, capsys
):
    """--select-seed: every evaluation during training and the last policy are also evaluated with
    the selection seed (evals.csv's select_ columns); model_best.pt holds the actor of the best one,
    by success, then by mean return; eval_best.json is its evaluation with the reported seed, and
    `ippo.py eval --best` reproduces it. Without the flag nothing of this is written."""
    kw = dict(
        env=1,
        steps=2000,
        learning_starts=500,
        eval_every=1000,
        eval_episodes=8,
        planner_resolution=0.0,
        progress=False,
    )
    ippo.train(ippo.Config(**ippo.VARIANTS["DDPG"], select_seed=2027, **kw), out=tmp_path / "sel")
    ippo.train(ippo.Config(**ippo.VARIANTS["DDPG"], **kw), out=tmp_path / "plain")
    rows = list(csv.DictReader((tmp_path / "sel" / "evals.csv").open()))
    assert [r["env_steps"] for r in rows] == ["0", "1008", "2000"]
    key = lambda r: (float(r["select_success_rate"]), float(r["select_mean_return"]))
    best = max(rows, key=key)  # max keeps the first of equal keys, as the trainer does
    model = torch.load(tmp_path / "sel" / "model_best.pt", weights_only=True)
    assert model["selected_at"] == int(best["env_steps"])
    last = torch.load(tmp_path / "sel" / "model.pt", weights_only=True)
    assert torch.equal(model["actor"]["net.0.weight"], last["actor"]["net.0.weight"]) == (
        model["selected_at"] == 2000
    )
    plain = list(
        csv.DictReader((tmp_path / "plain" / "evals.csv").open())
    )  # the selection changes no training
    assert [{k: r[k] for k in plain[0]} for r in rows] == plain
    assert (tmp_path / "sel" / "curve.csv").read_bytes() == (
        tmp_path / "plain" / "curve.csv"
    ).read_bytes()
    assert not {"model_best.pt", "eval_best.json"} & {
        p.name for p in (tmp_path / "plain").iterdir()
    }
    ppo = dict(
        env=1,
        steps=1024,
        rollout=64,
        eval_every=512,
        eval_episodes=3,
        planner_resolution=0.0,
        progress=False,
    )
    for name, extra in (
        ("ppo_sel", dict(select_seed=2027)),
        ("ppo_plain", {}),
    ):  # PPO's checkpoints, the same
        ippo.train(ippo.Config(**ippo.VARIANTS["PPO"], **ppo, **extra), out=tmp_path / name)
    assert (tmp_path / "ppo_sel" / "curve.csv").read_bytes() == (
        tmp_path / "ppo_plain" / "curve.csv"
    ).read_bytes()
    assert (tmp_path / "ppo_sel" / "eval.json").read_bytes() == (
        tmp_path / "ppo_plain" / "eval.json"
    ).read_bytes()
    ippo.main(["eval", "--run", str(tmp_path / "sel"), "--best"])
    assert "identical to the stored eval_best.json" in capsys.readouterr().out


def test_the_selection_never_sees_the_reported_episodes(monkeypatch):
    """--select-seed 2027: every evaluation that chooses the policy runs with the selection seed on
    episodes whose starts and goals are not the reported ones (seed 2026), and the reported
    evaluations (during training, the final one) never run with the selection seed."""
    calls, evaluate = [], ippo.evaluate

    def spy(actor, env, seed, device, *a, **k):
        ev = evaluate(actor, env, seed, device, *a, **k)
        calls.append((seed, tuple(tuple(e["path"][0]) + tuple(e["goal"]) for e in ev["episodes"])))
        return ev

    monkeypatch.setattr(ippo, "evaluate", spy)
    cfg = ippo.Config(
        **ippo.VARIANTS["PPO"],
        env=1,
        steps=1024,
        rollout=64,
        eval_every=512,
        eval_episodes=3,
        select_seed=2027,
        planner_resolution=0.0,
        progress=False,
    )
    ippo.train(cfg)
    chosen = [episodes for seed, episodes in calls if seed == 2027]
    reported = [episodes for seed, episodes in calls if seed == 2026]
    assert [seed for seed, _ in calls] == [
        2026,
        2027,
        2026,
        2027,
        2026,
    ]  # at 0; the last policy; the chosen one
    assert not set().union(*chosen) & set().union(*reported)  # no start and goal in common


def test_selection_keeps_a_copy_of_the_best_actor_by_success_then_return():
    """RunLog.select with a stub selection evaluation: the best is the highest success, then the
    highest mean return, an exact tie keeps the earlier, and the kept weights are a copy (training
    goes on changing the live actor)."""
    results = [(0.2, -50.0), (0.6, -90.0), (0.6, -40.0), (0.6, -40.0), (0.4, 10.0)]
    todo = iter(results)
    stub = lambda actor: dict(
        summary=dict(zip(("success_rate", "mean_return"), next(todo), strict=True))
    )
    log = ippo.RunLog(ippo.Config(progress=False), selector=stub)
    actor = torch.nn.Linear(1, 1)
    for step, result in enumerate(results):
        log.env_steps = 1000 * step
        with torch.no_grad():
            actor.weight.fill_(step)
        assert log.select(actor) == list(result)  # evals.csv's select_ columns
    assert log.best[1] == 2000 and log.best[0] == [0.6, -40.0]
    assert log.best[2]["weight"].item() == 2.0 and actor.weight.item() == 4.0
    assert ippo.RunLog(ippo.Config(progress=False)).select(actor) == []


class FixedAction(torch.nn.Module):
    """An actor that gives one action whatever the state
    (a parameter, so that an optimizer can step it)."""

    def __init__(self, a):
        super().__init__()
        self.a = torch.nn.Parameter(torch.tensor(a))

    def forward(self, s):
        return self.a.expand(len(s), -1)


def test_ddpg_target_takes_the_target_actors_action_into_the_target_critic():
    """y = r + gamma Q'(s', mu'(s')) with a target critic that reads the action (Q' = the sum of a):
    the target actor's action counts, in bellman_target and in ddpg_update's critic loss,
    not the actor's."""
    sum_q = lambda s, a, both=False: a.sum(-1)
    r, term, s2 = torch.tensor([1.0, 1.0]), torch.tensor([0.0, 1.0]), torch.zeros(2, 4)
    assert ippo.bellman_target(
        r, term, s2, FixedAction([0.5, 0.25]), sum_q, 0.9
    ).tolist() == pytest.approx([1.675, 1.0])
    torch.manual_seed(0)
    actor, actor_t, critic = (
        FixedAction([-1.0, -1.0]),
        FixedAction([0.5, 0.25]),
        ippo.QCritic(4, 2, 8),
    )
    critic_t = ippo.QCritic(4, 2, 8)
    critic_t.forward = sum_q  # its weights only for the soft update
    batch = (
        torch.rand(8, 4),
        torch.rand(8, 2) * 2 - 1,
        torch.rand(8),
        torch.rand(8, 4),
        torch.zeros(8),
    )
    with torch.no_grad():
        want = ((critic(batch[0], batch[1]) - (batch[2] + 0.9 * 0.75)) ** 2).mean().item()
    opts = (
        torch.optim.Adam(actor.parameters(), lr=1e-3),
        torch.optim.Adam(critic.parameters(), lr=1e-3),
    )
    stats = ippo.ddpg_update(
        batch, actor, critic, actor_t, critic_t, *opts, ippo.Config(algo="ddpg", gamma=0.9)
    )
    assert stats["q_loss"] == pytest.approx(want, rel=1e-5)


def test_ddpg_stores_each_episodes_own_next_state_bootstraps_truncation_and_restarts_its_noise(
    monkeypatch,
):
    """DDPG on stub episodes of 5-7 steps (odd ones truncated) with its updates switched off, so mu
    stays the initial actor: every stored s' is the next state of the same episode (the final one at
    an episode's end, not the reset's), only termination is stored as terminal, the reward is
    scaled, and the OU noise a - mu(s) has lag-1 correlation 1 - theta = 0.85 within an episode and
    none across an episode start."""
    made = []

    class Recording(ippo.ReplayBuffer):
        def __init__(self, *args):
            super().__init__(*args)
            made.append(self)

    monkeypatch.setattr(ippo, "ReplayBuffer", Recording)
    monkeypatch.setattr(ippo, "ddpg_update", lambda *args: {})
    N = 64
    cfg = ippo.Config(
        **ippo.VARIANTS["DDPG"], num_envs=N, steps=N * 120, learning_starts=0, progress=False
    )
    r = ippo.train(
        cfg, env_fn=lambda n, seed, evaluation: StubEnv(n, lengths=(5, 6, 7)), evaluation=False
    )
    buf = made[0]
    k = buf.n // N
    obs, nxt, act = (x[: k * N].reshape(k, N, -1) for x in (buf.obs, buf.next_obs, buf.act))
    term, rew = buf.term[: k * N].reshape(k, N), buf.rew[: k * N].reshape(k, N)
    L = np.resize([5, 6, 7], N)
    step, ep = obs[..., 2], obs[..., 1]
    np.testing.assert_array_equal(step, np.arange(k)[:, None] % L)
    np.testing.assert_array_equal(nxt[..., 2], step + 1)  # s' of the same episode ...
    np.testing.assert_array_equal(nxt[..., 1], ep)  # ... also at its last step
    last = step == L - 1
    np.testing.assert_array_equal(term, last & (ep % 2 == 0))  # truncation is not terminal
    np.testing.assert_allclose(rew, 0.01 * act[..., 0], rtol=1e-6)
    actor = ippo.DDPGActor(4, 3, cfg.ddpg_hidden)
    actor.load_state_dict(r["model"]["actor"])
    with torch.no_grad():
        x = act - actor(torch.as_tensor(obs)).numpy()
    ok = (np.abs(act) < 0.999).all(-1)  # not clipped to [-1, 1]
    pair = ok[1:] & ok[:-1]
    corr = lambda sel: np.corrcoef(x[1:][sel].ravel(), x[:-1][sel].ravel())[0, 1]
    start = step[1:] == 0
    assert corr(pair & ~start) == pytest.approx(0.85, abs=0.03)
    assert abs(corr(pair & start)) < 0.08


def test_bellman_target_cuts_at_termination():
    """A constant target critic, 5.0: y = r + gamma Q', r alone where the episode terminated."""
    mu = ippo.DDPGActor(4, 2, 8)
    r, term, s2 = torch.tensor([1.0, 1.0]), torch.tensor([0.0, 1.0]), torch.zeros(2, 4)
    assert ippo.bellman_target(r, term, s2, mu, constant_q(5.0), 0.9).tolist() == pytest.approx(
        [5.5, 1.0]
    )


# -- whole runs ------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["IPPO", "DDPG"])
@end_to_end
def test_two_runs_with_one_seed_give_identical_curves(variant):
    steps = (
        2100 if variant == "IPPO" else 1200
    )  # IPPO: one update, then acting with the updated policy
    cfg = ippo.Config(
        env=1,
        seed=3,
        steps=steps,
        eval_episodes=3,
        progress=False,
        learning_starts=400,
        **ippo.VARIANTS[variant],
    )
    a, b = ippo.train(cfg), ippo.train(cfg)
    assert len(a["curve"]) > 5
    assert a["curve"] == b["curve"]
    assert a["eval"] == b["eval"]
    c = ippo.train(ippo.replace(cfg, seed=4))
    assert c["curve"] != a["curve"]


def test_the_learning_rate_anneals_to_zero_over_whichever_budget_ends_first(monkeypatch):
    """With --anneal-lr and 64 stub episodes of 128 steps (16 envs: 16 episodes per rollout, four
    rollouts, the last of which ends the run), the updates see 1, 3/4 and 1/2 of the rate: the
    episode budget ends first, not the 50 M step cap (over which the rate would stay at 99.99 %)."""
    seen = []
    real = ippo.PPOAgent.update
    monkeypatch.setattr(
        ippo.PPOAgent,
        "update",
        lambda self, buf: seen.append(self.opt.param_groups[0]["lr"]) or real(self, buf),
    )
    cfg = ippo.Config(anneal_lr=True, episodes=64, lr=1e-3, progress=False)
    ippo.train(cfg, env_fn=lambda n, seed, evaluation: StubEnv(n, lengths=(128,)), evaluation=False)
    assert seen == pytest.approx([1e-3, 0.75e-3, 0.5e-3])
    log = ippo.RunLog(ippo.replace(cfg, episodes=10, steps=1000))
    log.env_steps, log.rows = 300, [None] * 2
    assert log.budget_used() == pytest.approx(0.3)


def test_one_seed_gives_the_env_and_the_trainer_streams_of_their_own():
    """seed_everything spawns two streams from one seed: the same seed gives the same pair, and the
    env's stream is neither the trainer's nor numpy's default_rng(seed), so start jitter and action
    noise share no bits."""
    rng, env_seed = ippo.seed_everything(ippo.Config(seed=3))
    again, env_seed2 = ippo.seed_everything(ippo.Config(seed=3))
    assert env_seed == env_seed2 and np.array_equal(rng.random(8), again.random(8))
    env_draws = np.random.default_rng(env_seed).random(8)
    assert not np.allclose(env_draws, ippo.seed_everything(ippo.Config(seed=3))[0].random(8))
    assert not np.allclose(env_draws, np.random.default_rng(3).random(8))
    assert ippo.seed_everything(ippo.Config(seed=4))[1] != env_seed


@end_to_end
def test_ppo_learns_tiny_open_map():
    """No obstacles, goal 10 m away on the ground: PPO reaches it in >= 80 % of the
    jittered evaluation episodes after 80k env steps (about 20 s)."""
    cfg = ippo.Config(seed=0, steps=80_000, lr=1e-3, progress=False)
    r = ippo.train(cfg, env_fn=tiny_env_fn(cfg, Map(start=(5, 5, 0), goal=(15, 5, 0))))
    assert r["meta"]["stop_reason"] == "steps" and r["meta"]["env_steps"] >= 80_000
    assert r["eval"]["summary"]["success_rate"] >= 0.8
    assert r["eval"]["summary"]["mean_flight_length"] < 1.0


def test_a_record_trained_with_the_stored_ou_likelihood_counts_as_trained_with_other_settings(
    tmp_path,
):
    """A run with the stored-draw OU likelihood: the grid counts it as trained with other settings
    than the default."""
    run = tmp_path / f"IPPO-e3-s{experiments.PROFILES['paper']['first_seed']}"
    run.mkdir()
    _, kw = next(job for job in experiments.grid("paper") if job[0] == run.name)
    trained = ippo.replace(ippo.Config(), **ippo.VARIANTS["IPPO"], **kw)
    (run / "config.json").write_text(json.dumps(dict(ippo.asdict(trained), ou_likelihood="stored")))
    assert experiments.stale_settings(run, kw) == [("ou_likelihood", "stored", "recomputed")]
    (run / "config.json").write_text(
        json.dumps(dict(ippo.asdict(trained), env_kwargs='{"sigma_over": 0.5}'))
    )
    assert experiments.stale_settings(run, kw) == [("env_kwargs", '{"sigma_over": 0.5}', "")]


@end_to_end
def test_a_lidar_with_seven_rays_trains_ippo_with_no_edit_outside_env_py(tmp_path):
    """The observation layout is derived from LIDAR_ANGLES (env.STATE, obs_layout): a copy of the
    kit whose env.py keeps the first 7 rays trains IPPO (the attention critic's tokens included) and
    re-evaluates it."""
    kit = tmp_path / "kit"
    kit.mkdir()
    for name in ("ippo.py", "runs.py", "env.py", "planner.py"):
        shutil.copy(HERE / name, kit / name)
    text = (kit / "env.py").read_text()
    rays = re.search(r"LIDAR_ANGLES = np.radians\(\s*\[.*?\]\s*\)", text, re.S)[0]
    (kit / "env.py").write_text(
        text.replace(
            rays,
            "LIDAR_ANGLES = np.radians([(0, 0), (90, 0), (-90, 0), (45, 0), "
            "(-45, 0), (0, 45), (0, -45)])",
        )
    )
    run = [sys.executable, str(kit / "ippo.py")]
    subprocess.run(
        run
        + [
            "train",
            "--variant",
            "IPPO",
            "--steps",
            "256",
            "--rollout",
            "32",
            "--eval-episodes",
            "2",
            "--max-steps",
            "20",
            "--planner-resolution",
            "0",
            "--no-progress",
            "--out",
            str(tmp_path / "run"),
        ],
        check=True,
        capture_output=True,
        cwd=tmp_path,
        timeout=300,
    )
    model = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert model["obs_dim"] == 3 + 3 + 4 + 7 + 2  # the learnable task's goal offset after the rays
    again = subprocess.run(
        run + ["eval", "--run", str(tmp_path / "run")], capture_output=True, text=True, timeout=300
    )
    assert "identical to the stored eval.json" in again.stdout, again.stdout + again.stderr


def test_a_run_on_training_maps_is_evaluated_on_held_out_maps(tmp_path):
    """--maps 2 trains on the class's first two training maps; --heldout-maps 3 evaluates one
    episode on each of the first three validation maps, during training (evals.csv) and at
    the end (heldout.json, each episode against its own map's optimum)."""
    cfg = ippo.Config(
        env=1,
        steps=256,
        rollout=32,
        max_steps=20,
        eval_episodes=2,
        eval_every=128,
        maps="2",
        heldout_maps=3,
        planner_resolution=2.0,
        progress=False,
    )
    train_env = ippo.make_env(cfg, 4, 0)
    assert [m.name for m in train_env.pool] == [
        f"env1-seed{env.MAP_SEEDS['train'][0] + k}" for k in range(2)
    ]
    ippo.train(cfg, out=tmp_path / "run")
    held = json.loads((tmp_path / "run" / "heldout.json").read_text())
    lo = env.MAP_SEEDS["validation"][0]
    assert held["maps"] == [f"env1-seed{lo + k}" for k in range(3)] and held["summary"]["n"] == 3
    for e, name in zip(held["episodes"], held["maps"], strict=True):
        m = make_map(1, seed=int(name.split("seed")[1]))
        assert e["optimum_J"] == pytest.approx(
            plan_energy_optimal(m, 2.0, e["path"][0], e["goal"])["energy_J"]
        )
    with open(tmp_path / "run" / "evals.csv") as f:
        rows = list(csv.DictReader(f))
    assert (
        len(rows) == 2 and float(rows[-1]["success_rate"]) == held["summary"]["success_rate"]
    )  # at 0 and at the end
    assert float(rows[-1]["mean_return"]) == pytest.approx(held["summary"]["mean_return"])
    for bad in ("0", "x", "-1"):
        with pytest.raises(SystemExit, match="--maps must be"):
            check_config(dataclasses.replace(cfg, maps=bad))


def test_the_trainer_builds_the_learnable_task_and_the_paper_is_one_flag_away():
    """The trainer's envs are env.py's learnable task: sigma = 2 m^2 in Eq. 15, where the paper's is
    0.5 (the learning study's section 9: 1 m below h_obs = 2 m the bell is exp(-1 / 2) = 0.61, not
    exp(-2) = 0.14), and the goal offset clipped to +-5 m as 2 more inputs, which attention takes as
    one more token. The evaluation env has the same task but the evaluation's protocol: no exploring
    starts, jitter 1.5 m."""
    pos = np.array([[16.0, 25, 1.0]])  # 4 m before a 1.5 m wall: L_obstacle = 1
    m = Map(boxes=[[20, 0, 0, 20.5, 50, 1.5]], walls=[0], start=(5, 25, 0), goal=(45, 25, 0))
    for cfg, sigma, dim in (
        (ippo.Config(), 2.0, env.OBS_DIM + 2),
        (ippo.Config(task="paper"), 0.5, env.OBS_DIM),
        (ippo.Config(env_kwargs='{"sigma_over": 1.0, "goal_local": 0}'), 1.0, env.OBS_DIM),
    ):
        for evaluation in (False, True):
            e = ippo.make_env(cfg, 1, 0, evaluation=evaluation)
            assert (e.cfg.sigma_over, e.obs_dim) == (sigma, dim)
            explore = 0.0 if evaluation or cfg.task == "paper" else 0.75
            assert (e.cfg.explore_starts, e.cfg.start_jitter) == (
                explore,
                1.5 if evaluation or cfg.task != "paper" else 0.0,
            )
        assert env.traversal_bell(m, pos, e.cfg)[1][0, 0] == pytest.approx(math.exp(-1 / sigma))
    local = AmphibiousEnv(3, num_envs=1, task="learnable").obs_layout
    groups = ippo.token_groups(
        env.STATE, "groups"
    )  # position, velocity, goal, then one token a ray
    assert groups == [[0, 1, 2], [3, 4, 5], [6, 7, 8, 9]] + [[10 + k] for k in range(env.N_RAYS)]
    assert ippo.token_groups(env.STATE, "scalars") == [[i] for i in range(env.OBS_DIM)]
    assert ippo.token_groups(local, "groups") == groups + [
        [env.OBS_DIM, env.OBS_DIM + 1]
    ]  # the goal offset's token
    with pytest.raises(ValueError, match="--attn-tokens groups needs the env's obs_layout"):
        ippo.Critic(env.OBS_DIM, ippo.Config(attn=True))  # an env that does not name its parts


def test_goal_misses_measure_the_failed_episodes_against_their_jittered_goals(tmp_path):
    """Section 10 of the learning study: a failed episode that passes 1.2 m beside its jittered
    goal is a near miss; its distance to the nominal goal (45, 45, 0) is measured as well. It
    got past both of Env 3's walls (x = 16.1 and 30.5 m), one that hops the first and crashes
    into the second got past one, and one that waits at the start none."""
    cfg = ippo.Config(env=3, eval_episodes=4)
    e = ippo.make_env(cfg, 4, cfg.eval_seed, evaluation=True)
    e.reset(seed=cfg.eval_seed)
    g = e.goal[1]
    near = [
        [5.0, 5.0, 0.0],
        [20.0, 20.0, 3.0],
        (g + [0, 1.2, 0]).tolist(),
        (g + [0, 3.0, 0]).tolist(),
    ]
    run = tmp_path / "ippo-e3-s0"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(ippo.asdict(cfg)))
    (run / "eval.json").write_text(
        json.dumps(
            dict(
                seed=cfg.eval_seed,
                episodes=[
                    dict(success=1, collision=0, steps=60, path=[e.goal[0].tolist()]),
                    dict(success=0, collision=1, steps=70, path=near),
                    dict(
                        success=0,
                        collision=1,
                        steps=20,
                        path=[[5.0, 5.0, 0.0], [20.0, 20.0, 2.0], [30.5, 25.0, 1.0]],
                    ),
                    dict(
                        success=0, collision=0, steps=800, path=[[5.0, 5.0, 0.0], [10.0, 30.0, 0.0]]
                    ),
                ],
            )
        )
    )
    md = study.goal_misses({"ippo-e3": [run]}, tmp_path / "m.csv")
    with open(tmp_path / "m.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["episode"] for r in rows] == ["1", "2", "3"] and rows[0]["collision"] == "1"
    assert [r["walls_crossed"] for r in rows] == ["2", "1", "0"]
    assert float(rows[0]["to_goal_m"]) == 1.2
    nominal = min(np.linalg.norm(np.array(near) - [45, 45, 0], axis=1))
    assert float(rows[0]["to_nominal_m"]) == pytest.approx(nominal, abs=0.005)
    assert "| ippo-e3 | 3 | 1 | 1.20-1.20 |" in md and md.endswith(" | 1 |")
    assert 0 < np.linalg.norm(g[:2] - [45, 45]) <= 1.5  # the goal is jittered, as in the evaluation


def test_study_table_reports_success_first_90_and_early_training(tmp_path):
    """The study's table: a seed's final success, its first evaluation at >= 90 % with its share of
    the wall time, its training episodes that reached the goal in the first 0.2 M env steps, and the
    mean length of those that ended between 0.05 and 0.1 M env steps."""
    for seed, final, wins in ((0, 1.0, [0, 1, 1, 0, 1]), (1, 0.0, [0, 0, 0, 0, 0])):
        d = tmp_path / f"ippo-e3-s{seed}"
        d.mkdir()
        (d / "eval.json").write_text(json.dumps({"summary": {"success_rate": final}}))
        (d / "meta.json").write_text(json.dumps({"env_steps": 400_000, "wall_time_s": 240.0}))
        (d / "evals.csv").write_text(
            "env_steps,success_rate\n0,0.0\n100000,0.92\n400000,%s\n" % final
        )
        ends, lengths = (
            [50_000, 60_000, 100_000, 150_000, 200_000],
            [40, 90 + 60 * seed, 30 + 60 * seed, 80, 20],
        )
        (d / "curve.csv").write_text(
            "episode,env_steps,success,steps\n"
            + "".join(
                f"{i},{s},{w},{n}\n"
                for i, (s, w, n) in enumerate(zip(ends, wins, lengths, strict=True))
            )
        )
    md = study.study_table(study.group_runs(tmp_path.iterdir()))
    # the first episode ended at 50k, outside (50k, 100k]: seed 0 (90 + 30) / 2 = 60 steps,
    # seed 1 (150 + 90) / 2 = 120
    assert (
        "| ippo-e3 | 2 | 400,000 | 50 % | 100, 0 | 0.10 M, 1.0 min; 0.10 M, 1.0 min | 3, "
        "0 | 60, 120 |" in md
    )
    assert study.early_successes(tmp_path / "ippo-e3-s0", steps=100_000) == 2
    assert study.early_length(tmp_path / "ippo-e3-s0", lo=0, hi=50_000) == 40
    assert np.isnan(
        study.early_length(tmp_path / "ippo-e3-s1", lo=300_000, hi=400_000)
    )  # no episode ended there
    (tmp_path / "ippo-e3-s1" / "curve.csv").write_text(
        "episode,env_steps,return,success\n1,60000,-5.0,0\n"
    )
    md = study.study_table(
        study.group_runs(tmp_path.iterdir())
    )  # results/runs keeps no steps column
    assert "| 3, 0 | 60, – |" in md


def test_best_evaluation_during_training():
    evals = {
        "env_steps": np.array([0.0, 50_000, 100_000, 150_000]),
        "success_rate": np.array([0.0, 0.96, 0.96, 0.12]),
    }
    assert experiments.best_evaluation(evals) == (96.0, 50_000)  # the first time it was best
    assert experiments.best_evaluation(None) == (None, None)


# --------------------------------------------------------------------------------------
# Part 3: the grid, the statistics and the report (reproduce.sh)
# --------------------------------------------------------------------------------------
def test_bootstrap_interval_and_permutation_test_by_hand():
    lo, hi = experiments.bootstrap_ci([0.0, 1.0])
    assert lo == 0.0 and hi == 1.0  # resampling two seeds: means 0, 0.5 or 1
    assert np.isnan(experiments.bootstrap_ci([0.7])[0])  # one seed: no interval
    lo, hi = experiments.bootstrap_ci([0.8, 0.9, 1.0, 0.7, 0.6])
    assert 0.6 < lo < 0.8 < hi < 1.0
    # a = (1, 1, 1), b = (0, 0, 0): of the C(6, 3) = 20 splits only the two extreme ones
    # have |mean difference| >= 1, so the exact two-sided p is 2 / 20
    assert experiments.permutation_p([1, 1, 1], [0, 0, 0]) == pytest.approx(0.1)
    assert experiments.permutation_p([0.5, 0.6], [0.5, 0.6]) == 1.0
    # C(16, 8) = 12,870 splits <= 20,000: still exact, and far apart samples give p = 2 / 12,870
    assert experiments.permutation_p(np.arange(8.0), np.arange(8.0) + 100) == pytest.approx(
        2 / 12870
    )
    p = experiments.permutation_p(
        np.arange(10.0), np.arange(10.0) + 100
    )  # 184,756 splits: 20,000 random ones
    assert 1 / 20_001 <= p <= 5 / 20_001 and experiments.smallest_p(10, 10) == pytest.approx(
        1 / 20_001
    )


def test_table_cells_with_and_without_intervals(tmp_path):
    rows = [("PPO", (0.5, 0.25, 0.75), 3), ("optimal", 1.0, None), ("DDPG", None, 2)]
    md = experiments.write_table(tmp_path, "t", ["algorithm", "energy", "seeds"], rows, digits=2)
    assert (
        "| PPO | 0.50 [0.25, 0.75] | 3 |" in md
        and "| optimal | 1.00 | – |" in md
        and "| DDPG | – | 2 |" in md
    )
    with open(tmp_path / "t.csv") as f:
        table = list(csv.reader(f))
    assert table[0] == ["algorithm", "energy", "energy CI low", "energy CI high", "seeds"]
    assert table[1] == ["PPO", "0.5", "0.25", "0.75", "3"] and table[2] == [
        "optimal",
        "1.0",
        "",
        "",
        "",
    ]
    assert table[3] == ["DDPG", "", "", "", "2"]


def test_grid_holds_the_paper_protocol_seed_by_seed():
    jobs = experiments.grid("paper")
    names = [n for n, _ in jobs]
    assert len(jobs) == experiments.PROFILES["paper"]["seeds"] * PER_SEED and len(
        set(names)
    ) == len(names)
    env3 = {kw["variant"] for _, kw in jobs if kw["env"] == 3}
    assert env3 == set(experiments.ABLATION) | {"DDPG", "DDPG_TWIN"}
    ddpg = {
        kw["variant"]: kw["updates_per_step"] for _, kw in jobs if kw["variant"].startswith("DDPG")
    }
    assert ddpg == {
        "DDPG": 1,
        "DDPG_TWIN": 1,
    }  # the study's section 20: its rule's setting, the twin the same
    assert {kw["variant"] for _, kw in jobs if kw["env"] == 1} == set(experiments.COMPARISON)
    assert [kw["seed"] for _, kw in jobs] == sorted(
        kw["seed"] for _, kw in jobs
    )  # whole seeds first
    assert len({kw["steps"] for _, kw in jobs}) == 1  # one budget for all
    assert len(experiments.grid("quick", seeds=3)) == 3 * PER_SEED


def test_a_grid_variants_own_settings_reach_its_runs_only(monkeypatch):
    """GridVariant.settings: the grid trains that variant with them (DDPG's tuned settings),
    the others not."""
    monkeypatch.setitem(
        experiments.GRID,
        "DDPG",
        dataclasses.replace(experiments.GRID["DDPG"], settings=(("tau", 0.001),)),
    )
    jobs = experiments.grid("paper", seeds=1)
    assert {kw["variant"] for _, kw in jobs if kw.get("tau") == 0.001} == {"DDPG"}
    assert sum("tau" in kw for _, kw in jobs) == 3


def test_grid_refuses_a_finished_run_trained_with_other_settings(tmp_path, capsys):
    name, kw = experiments.grid("smoke")[0]
    run = tmp_path / name
    run.mkdir()
    cfg = ippo.asdict(ippo.replace(ippo.Config(), **ippo.VARIANTS[kw["variant"]], **kw))
    (run / "meta.json").write_text("{}")
    del cfg["ent_coef"]  # a run without a field counts as trained with the default
    (run / "config.json").write_text(json.dumps(dict(cfg, progress=True, threads=2)))
    assert (
        len(experiments.job_lines("smoke", None, tmp_path)) == PER_SEED - 1
    )  # the matching run counts as finished
    assert f"1 finished, {PER_SEED - 1} to do" in capsys.readouterr().err
    (run / "config.json").write_text(
        json.dumps(dict(cfg, log_std_init=-0.5))
    )  # e.g. a run trained with another default
    with pytest.raises(SystemExit, match=f"1 finished run.*{name}: log_std_init -0.5, now -1.0"):
        experiments.job_lines("smoke", None, tmp_path)
    (run / "config.json").write_text(json.dumps(dict(cfg, task="paper")))
    with pytest.raises(SystemExit, match=f"{name}: task 'paper', now 'learnable'"):
        experiments.job_lines("smoke", None, tmp_path)
    del cfg[
        "max_steps"
    ]  # a run without a field the grid sets: the default (800), not the grid's 50
    (run / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(SystemExit, match=f"{name}: max_steps 800, now 50"):
        experiments.job_lines("smoke", None, tmp_path)
    for broken in ('{"lr": 0.1', "null"):  # cut off mid-write; not an object
        (run / "config.json").write_text(broken)
        with pytest.raises(SystemExit, match="no readable config.json"):
            experiments.job_lines("smoke", None, tmp_path)


def test_grid_status_counts_finished_and_training_runs_and_the_time_to_go(tmp_path):
    """Two runs of a todo file, a PPO run finished and an IPPO run 100k of 200k env steps into
    training (its curve.csv in the hidden partial folder): the status line counts them, adds up the
    env steps, and with 10 min elapsed says how long the rest takes at that rate, each run weighted
    by its SPEED-estimated time."""
    ppo, ippo_run = tmp_path / "PPO-e1-s0", tmp_path / "IPPO-e1-s0"
    ppo.mkdir()
    (ppo / "meta.json").write_text("{}")
    (tmp_path / ".IPPO-e1-s0.partial-x").mkdir()
    (tmp_path / ".IPPO-e1-s0.partial-x" / "curve.csv").write_text(
        ",".join(ippo.CURVE) + "\n1,90000,0\n2,100000,0\n"
    )
    todo = tmp_path / ".todo"
    todo.write_text(
        "\n".join(
            f"python ippo.py train --variant {v} --steps 200000 --out {d}"
            for v, d in (("PPO", ppo), ("IPPO", ippo_run))
        )
        + "\n"
    )
    runs = experiments.todo_runs(todo)
    assert runs == [
        (ppo, dict(variant="PPO", steps=200_000)),
        (ippo_run, dict(variant="IPPO", steps=200_000)),
    ]
    cost = {v: 200_000 / experiments.SPEED[v] + 5 for v in ("PPO", "IPPO")}
    done = cost["PPO"] + cost["IPPO"] / 2
    to_go = 10 * (cost["PPO"] + cost["IPPO"] - done) / done
    assert experiments.grid_status(runs, 600.0) == (
        f"grid: 1 of 2 runs finished, 1 training; 0.30 of 0.40 M env steps; "
        f"10.0 min elapsed, about {to_go:.0f} min to go"
    )
    assert experiments.env_steps_so_far(tmp_path / "PPO-e2-s0") == 0  # not started: 0 env steps


def test_machine_speed_is_the_median_of_the_runs_finished_here(tmp_path):
    import socket

    for i, (v, sps) in enumerate(
        (v, sps) for v in experiments.SPEED for sps in (1000.0, 3000.0, 2000.0)
    ):
        d = tmp_path / f"{v}-s{i}"
        d.mkdir()
        (d / "meta.json").write_text(
            json.dumps(
                dict(
                    hostname=socket.gethostname(),
                    env_steps=500_000,
                    steps_per_second=sps,
                    command=f"train --variant {v} --out x",
                )
            )
        )
    assert experiments.machine_speed(tmp_path) == {v: 2000.0 for v in experiments.SPEED}


def test_reproduce_checks_its_paths_and_settings_before_any_run(tmp_path):
    """A report folder that is a file, a --jobs that is no number, a runs folder that is a file: one
    line on stderr, before anything trains."""
    (tmp_path / "file").write_text("x")
    env = dict(os.environ, PYTHON=sys.executable)
    for args, message in (
        (
            ["--out", str(tmp_path / "file")],
            f"--out {tmp_path / 'file'} is a file, not a folder for the report",
        ),
        (["--jobs", "two"], "reproduce.sh: --jobs must be a whole number >= 1, got 'two'"),
        (
            ["--runs", str(tmp_path / "file")],
            f"reproduce.sh: --runs {tmp_path / 'file'} is a file, not a folder",
        ),
    ):
        cmd = [
            "bash",
            str(HERE / "reproduce.sh"),
            "--profile",
            "smoke",
            "--runs",
            str(tmp_path / "runs"),
        ] + args
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert p.returncode != 0 and message in p.stderr and "Traceback" not in p.stderr, p.stderr[
            -500:
        ]
        assert not list((tmp_path / "runs").glob("*-s0"))  # nothing trained
    p = subprocess.run(
        ["bash", str(HERE / "reproduce.sh"), "--help"], capture_output=True, text=True
    )
    assert (
        p.stdout.rstrip().endswith("or pass another --runs folder.") and "--out results" in p.stdout
    )


LEFTOVERS = (".lock", ".todo", ".finished")


@end_to_end
def test_reproduce_refusals_leave_no_lock_todo_or_runs_folder(tmp_path):
    """A refusal before the lock (--seeds 0, --seeds abc) or after it (a report folder that is a
    file, found by `python -m experiments jobs`): one line on stderr, exit non-zero, and neither the
    runs folder it would have made (nor its parent, made for it) nor a .lock, .todo or
    .finished is left."""
    (tmp_path / "file").write_text("x")
    env = dict(os.environ, PYTHON=sys.executable)
    for args, message in (
        (["--seeds", "0"], "--seeds must be a whole number >= 1, got '0'"),
        (["--seeds", "abc"], "--seeds must be a whole number >= 1, got 'abc'"),
        (
            ["--out", str(tmp_path / "file")],
            f"--out {tmp_path / 'file'} is a file, not a folder for the report",
        ),
    ):
        cmd = [
            "bash",
            str(HERE / "reproduce.sh"),
            "--profile",
            "smoke",
            "--runs",
            str(tmp_path / "new" / "r"),
        ] + args
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert (
            p.returncode != 0
            and len(p.stderr.strip().splitlines()) == 1
            and "Traceback" not in p.stderr
        ), p.stderr
        assert not (tmp_path / "new").exists(), (
            args,
            sorted(str(x.relative_to(tmp_path)) for x in tmp_path.rglob("*")),
        )
        assert message in p.stderr, p.stderr
    # a folder that was there stays, without the script's files
    (tmp_path / "old").mkdir()
    cmd = [
        "bash",
        str(HERE / "reproduce.sh"),
        "--profile",
        "smoke",
        "--runs",
        str(tmp_path / "old"),
        "--out",
        str(tmp_path / "file"),
    ]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert (
        p.returncode != 0
        and f"--out {tmp_path / 'file'} is a file, not a folder for the report" in p.stderr
    ), p.stderr[-500:]
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert (tmp_path / "old").is_dir() and list((tmp_path / "old").iterdir()) == []


@end_to_end
def test_reproduce_refuses_a_runs_folder_another_one_holds_and_leaves_its_files(tmp_path):
    """The lock keeps two reproduce.sh off one folder: with the lock held (as a first reproduce.sh
    holds it, an flock on RUNS/.lock), a second refuses in one line and leaves the first one's
    .lock, .todo and .finished."""
    import fcntl

    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / ".todo").write_text("the first one's plan\n")
    (runs / ".finished").write_text("3\n")
    with open(runs / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        p = subprocess.run(
            ["bash", str(HERE / "reproduce.sh"), "--profile", "smoke", "--runs", str(runs)],
            env=dict(os.environ, PYTHON=sys.executable),
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert (
        p.returncode == 1
        and p.stderr == f"reproduce.sh: another reproduce.sh is working on {runs}\n"
    ), p.stderr
    assert sorted(x.name for x in runs.iterdir()) == sorted(LEFTOVERS)
    assert (runs / ".todo").read_text() == "the first one's plan\n" and (
        runs / ".finished"
    ).read_text() == "3\n"


@end_to_end
def test_watch_of_a_missing_or_broken_todo_file_is_one_line(tmp_path):
    for content, message in (
        (None, "no such file"),
        ("not a train command\n", "line 1 is not an `ippo.py train`"),
    ):
        todo = tmp_path / "todo"
        if content is not None:
            todo.write_text(content)
        p = subprocess.run(
            [sys.executable, "-m", "experiments", "watch", "--todo", str(todo)],
            cwd=HERE,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert (
            p.returncode != 0
            and "Traceback" not in p.stderr
            and len(p.stderr.strip().splitlines()) == 1
        ), p.stderr
        assert p.stderr.startswith(f"python -m experiments: error: --todo {todo}: {message}"), (
            p.stderr
        )
        assert p.stdout == ""


@end_to_end
def test_watch_ends_by_itself_when_its_parent_has_ended(tmp_path):
    """The watcher's second safety, should reproduce.sh be killed without its trap (SIGKILL): it
    wakes every poll seconds and ends once it is no longer its parent's child; with --parent PID
    (what reproduce.sh passes) also when the parent ended while it was still starting."""
    import time

    todo = tmp_path / ".todo"
    todo.write_text(
        f"python ippo.py train --variant PPO --steps 1000 --out {tmp_path / 'PPO-e1-s0'}\n"
    )
    t0 = time.time()
    experiments.watch(
        todo, every=60.0, poll=0.1, parent=os.getpid()
    )  # not this process's parent: "gone"
    assert time.time() - t0 < 5
    # by hand: the shell that starts it ends after half a second, while it is still importing torch
    out = tmp_path / "watch.out"
    p = subprocess.run(
        [
            "bash",
            "-c",
            '"$0" -m experiments watch --todo "$1" --parent $$ > "$2" 2>&1 & echo $!; sleep 0.5',
            sys.executable,
            str(todo),
            str(out),
        ],
        cwd=HERE,
        capture_output=True,
        text=True,
        timeout=60,
    )
    pid, t0 = int(p.stdout), time.time()
    while running(pid) and time.time() - t0 < 90:
        time.sleep(0.2)
    alive = running(pid)
    if alive:
        os.kill(pid, 9)
    assert not alive and out.read_text() == "", out.read_text()


def running(pid):
    """Whether process pid runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def processes_with_sid(sid):
    """The processes whose SID (ps's sid column) is sid, ps itself aside: [(pid, args)]."""
    ps = subprocess.run(["ps", "-eo", "pid=,sid=,args="], capture_output=True, text=True).stdout
    return [
        (int(pid), args)
        for pid, s, args in (line.split(None, 2) for line in ps.splitlines() if line.strip())
        if int(s) == sid
    ]


def interrupt_smoke(runs, timeout=600):
    """Ctrl-C on `reproduce.sh --profile smoke --runs RUNS` once its first run trains (SIGINT to its
    process group, as a terminal sends it); meanwhile a second reproduce.sh on RUNS refuses. The
    script stops every process it started (the watcher, xargs, the train runs) within 30 s, its last
    line says how many runs finished, it exits 130, and it leaves no .lock, .todo, .finished or
    partial folder. Returns the number of runs finished (0 but on a very slow machine), for the
    caller's next, complete run of the profile."""
    import re
    import signal
    import time

    runs = Path(runs)
    before = sum(1 for _ in runs.glob("*/meta.json"))
    log = runs.parent / f"{runs.name}.interrupted.out"
    env = dict(os.environ, PYTHON=sys.executable)
    cmd = [
        "bash",
        str(HERE / "reproduce.sh"),
        "--profile",
        "smoke",
        "--runs",
        str(runs),
        "--jobs",
        "2",
    ]
    with (
        open(log, "w") as out
    ):  # SIGINT as a terminal's foreground job has it (a background job of a script ignores it)
        p = subprocess.Popen(
            cmd,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    try:
        t0 = time.time()
        while (
            not list(runs.glob(".*.partial-*")) and p.poll() is None and time.time() - t0 < timeout
        ):
            time.sleep(0.2)
        assert p.poll() is None and list(runs.glob(".*.partial-*")), log.read_text()[-1500:]
        second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert second.returncode == 1 and "another reproduce.sh is working on" in second.stderr, (
            second.stderr + "\n-- the first's log:\n" + log.read_text()[-1500:]
        )
        assert all(
            (runs / name).is_file() for name in LEFTOVERS
        )  # the first one's files are still there
        training = lambda: any("ippo.py train" in args for _, args in processes_with_sid(p.pid))
        t1 = (
            time.time()
        )  # a run may just have ended: wait for the next one's process, not on a clock
        while not training() and p.poll() is None and time.time() - t1 < timeout:
            time.sleep(0.05)
        assert training(), log.read_text()[-1500:]
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(timeout=30)
        t1 = time.time()
        while (
            processes_with_sid(p.pid) and time.time() - t1 < 5
        ):  # (an orphan's exit is reaped by init)
            time.sleep(0.1)
        left = processes_with_sid(p.pid)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        for pid, _ in processes_with_sid(p.pid):  # whatever a failing reproduce.sh left running
            os.kill(pid, signal.SIGKILL)
    text = log.read_text()
    assert rc == 130 and left == [], (rc, left, text[-1500:])
    last = text.rstrip("\n").splitlines()[-1]
    done = re.fullmatch(
        r"reproduce\.sh: interrupted; (\d+) of (\d+) runs finished, "
        r"the rest resume on the next run",
        last,
    )
    assert done and int(done[2]) == PER_SEED - before and text.count("interrupted") == 1, text[
        -1500:
    ]
    assert int(done[1]) == sum(1 for _ in runs.glob("*/meta.json")) - before
    assert not [x.name for x in runs.iterdir() if x.name in LEFTOVERS or ".partial-" in x.name]
    log.unlink()
    return int(done[1])


@end_to_end
def test_smoke_profile_end_to_end_writes_every_figure_and_table_and_resumes(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "out"
    cmd = [
        "bash",
        str(HERE / "reproduce.sh"),
        "--profile",
        "smoke",
        "--runs",
        str(runs),
        "--out",
        str(out),
        "--jobs",
        "2",
    ]
    envvars = dict(os.environ, PYTHON=sys.executable)
    done = interrupt_smoke(
        runs
    )  # Ctrl-C once the first run trains; the complete run below resumes after it
    r = subprocess.run(cmd, env=envvars, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    assert f"{done} finished, {PER_SEED - done} to do" in r.stderr
    counts = re.findall(rf"^\[(\d+) of {PER_SEED - done} finished\]", r.stdout, re.M)
    assert sorted(map(int, counts)) == list(
        range(1, PER_SEED - done + 1)
    )  # each count once, even when runs end together
    for name in experiments.FIGURES:
        for ext in ("png", "pdf"):
            assert (out / f"{name}.{ext}").stat().st_size > 5000, name
    tables = {}
    for name in experiments.TABLES:
        assert (out / f"{name}.md").is_file()
        with open(out / f"{name}.csv") as f:
            tables[name] = list(csv.DictReader(f))
    assert len(tables["table3_ablation_variants"]) == len(
        experiments.GRID
    )  # 7: the ablation's 5, DDPG, DDPG_TWIN
    t4 = tables["table4_paths_energy"]
    assert (
        len(t4) == 3 * (len(experiments.COMPARISON) + 2)
        and sum(r["algorithm"] == "optimal planner" for r in t4) == 3
    )
    assert [r["seeds"] for r in t4 if r["algorithm"] == experiments.RULE] == [
        "1"
    ] * 3  # the scripted controller
    opt = [float(r["energy kJ"]) for r in t4 if r["algorithm"] == "optimal planner"]
    assert opt == pytest.approx(
        [3.54, 4.74, 5.32], abs=0.01
    )  # the planner's energies (env.py --bench)
    assert [r["algorithm"] for r in tables["table5_reward_success"]] == (
        experiments.COMPARISON + [experiments.RULE]
    ) * 3
    assert [r["variant"] for r in tables["ablation_env3"]] == experiments.ABLATION
    assert len(tables["runs"]) == PER_SEED and len(tables["unseen_maps"]) == PER_SEED
    assert all(
        bool(r["paper success %"])
        == bool(experiments.GRID[r["algorithm"]].paper_table)  # DDPG_TWIN: none
        for r in tables["table5_reward_success"]
        if r["algorithm"] != experiments.RULE
    )
    readme = (out / "README.md").read_text()
    assert f"{PER_SEED} of {PER_SEED}" in readme and all(
        f"({name}.png)" in readme for name in experiments.FIGURES
    )
    # a run started from the command line records the hashes of both source files and the CPU
    # kernels
    meta = json.loads((runs / "IPPO-e3-s0" / "meta.json").read_text())
    assert meta["source_sha256"] == {
        n: hashlib.sha256((HERE / n).read_bytes()).hexdigest()
        for n in ("ippo.py", "env.py", "planner.py")
    }
    assert meta["cpu_capability"] == kernel_family() and meta["cpu_signature"] == cpu_signature()[0]
    assert (
        meta["cpu"]["torch"] == torch.backends.cpu.get_cpu_capability()
        and meta["cpu"]["flags"] == cpu_signature()[1]["flags"]
    )
    # out/runs: the records without the models, from which the same report can be rebuilt
    recs = sorted((out / "runs").iterdir())
    assert len(recs) == PER_SEED and not list((out / "runs").glob("*/model.pt"))
    for d in recs:
        eps = json.loads((d / "eval.json").read_text())["episodes"]
        assert len(eps) == 5 and sum("path" in e for e in eps) == 1  # the drawn episode's path only
    curves = sorted(d.name for d in recs if (d / "curve.csv").is_file())
    assert curves == sorted(f"{v}-e3-s0" for v in experiments.ABLATION)
    with (
        open(out / "runs" / "IPPO-e3-s0" / "curve.csv") as f,
        open(runs / "IPPO-e3-s0" / "curve.csv") as g,
    ):
        kept, full = list(csv.DictReader(f)), list(csv.DictReader(g))
    assert list(kept[0]) == experiments.CURVE_COLUMNS and kept == [
        {k: r[k] for k in experiments.CURVE_COLUMNS} for r in full
    ]
    experiments.report(out / "runs", tmp_path / "again", profile="smoke")
    experiments.save_records([], out)  # a report of no runs keeps the records
    assert len(list((out / "runs").iterdir())) == PER_SEED
    for name in experiments.TABLES:
        assert (tmp_path / "again" / f"{name}.csv").read_text() == (
            out / f"{name}.csv"
        ).read_text(), name
    # a second run trains only the run killed midway (its hidden partial folder is all that
    # is left of it), from the start; nothing else is trained again, and the retrained run
    # (the same seed) gives byte-identical figures: no creation dates in PNG and PDF
    figures = {p.name: p.read_bytes() for p in out.glob("fig*")}
    shutil.rmtree(runs / "PPO-e1-s0")
    (runs / ".PPO-e1-s0.partial-abc").mkdir()
    (runs / ".PPO-e1-s0.partial-abc" / "curve.csv").write_text("episode\n1\n")
    stamps = {p: p.stat().st_mtime_ns for p in runs.glob("*/meta.json")}
    r = subprocess.run(
        cmd[: cmd.index("--out")] + cmd[cmd.index("--out") + 2 :],
        env=envvars,
        capture_output=True,
        text=True,
        timeout=300,
    )  # this time the report goes to RUNS/report
    assert r.returncode == 0 and f"{PER_SEED - 1} finished, 1 to do" in r.stderr, r.stderr[-1500:]
    assert {p: p.stat().st_mtime_ns for p in runs.glob("*/meta.json")} == {
        **stamps,
        runs / "PPO-e1-s0" / "meta.json": (runs / "PPO-e1-s0" / "meta.json").stat().st_mtime_ns,
    }
    assert not list(runs.glob(".*partial*"))
    assert {p.name: p.read_bytes() for p in (runs / "report").glob("fig*")} == figures
    assert (
        experiments.job_lines("smoke", None, runs) == []
    )  # nothing left: no command, not even an empty line


# --------------------------------------------------------------------------------------
# Part 4: held-out seeds, energy against the lattice optimum, the claims ledger, learning speed
# --------------------------------------------------------------------------------------
def test_grid_trains_held_out_seeds_from_the_profiles_first_seed(tmp_path):
    jobs = experiments.grid("paper")
    assert sorted({kw["seed"] for _, kw in jobs}) == list(range(100, 108))
    assert all(name == f"{kw['variant']}-e{kw['env']}-s{kw['seed']}" for name, kw in jobs)
    assert all(
        "first_seed" not in kw and "seeds" not in kw for _, kw in jobs
    )  # Config overrides only
    assert {kw["seed"] for _, kw in experiments.grid("quick", seeds=2)} == {100, 101}
    assert {kw["seed"] for _, kw in experiments.grid("smoke")} == {0}
    lines = experiments.job_lines("quick", None, tmp_path, measure=False)
    assert len(lines) == PER_SEED and all("--seed 100 " in x and x.endswith("-s100") for x in lines)
    assert (
        experiments.seed_line({101, 100})
        == "100, 101: held out (no setting of the kit was chosen on them)"
    )
    assert experiments.seed_line({3, 100}).startswith(
        "100: held out"
    ) and "; 3: development seeds" in experiments.seed_line({3, 100})


def summary(success_rate, energy_J, ratio=None, **more):
    """A final evaluation's summary as the report reads it; ratio: its success_mean_energy_ratio."""
    return dict(
        success_rate=success_rate,
        success_mean_energy_J=energy_J,
        success_mean_path_length=60.0,
        success_mean_flight_length=20.0,
        success_mean_ground_length=40.0,
        success_mean_energy_ratio=ratio,
        **more,
    )


def test_report_table4_energy_over_each_episodes_own_optimum_and_the_seeds_at_the_goal():
    plan = dict(length=60.0, flight_length=3.0, ground_length=57.0, energy_J=4000.0)
    new = [
        dict(s=summary(0.96, 6000.0, 1.4)),
        dict(s=summary(0.88, 5000.0, 1.2)),
        dict(s=summary(1.0, 9000.0, 1.6)),
        dict(s=summary(0.0, None, None)),
    ]
    assert experiments.energy_ratio(new[0]) == 1.4 and experiments.energy_ratio(new[3]) is None
    assert [experiments.at_goal(r) for r in new] == [True, False, False, False]
    rows = experiments.table4_rows(
        {(1, "IPPO"): new, (1, "DDPG"): new[3:]}, {1: plan}
    )  # DDPG: no success, no ratio
    ippo_row, ddpg_row = (next(r for r in rows if r[1] == v) for v in ("IPPO", "DDPG"))
    assert (
        ippo_row[8][0] == pytest.approx((1.4 + 1.2 + 1.6) / 3)
        and ippo_row[9] == "own start and goal"
    )
    assert ippo_row[2:4] == (4, 3) and ippo_row[10] == 1  # 4 seeds, 3 with a success, 1 at the goal
    assert ddpg_row[9] == "–" and ddpg_row[10] == 0
    assert rows[-1][1] == "optimal planner" and rows[-1][7] == 4.0 and rows[-1][8] == 1.0


def test_report_unseen_map_energy_averages_the_successful_episodes_only():
    u = lambda sr, success_J, all_J: dict(
        summary=dict(n=25, success_rate=sr, success_mean_energy_J=success_J, mean_energy_J=all_J)
    )
    r = dict(unseen=[u(0.8, 10000.0, 30000.0), u(0.2, 20000.0, 50000.0), u(0.0, None, 90000.0)])
    assert experiments.unseen_success_energy(r) == pytest.approx(
        (20 * 10000 + 5 * 20000) / 25
    )  # 12,000 J
    assert experiments.unseen_success(r) == pytest.approx(100 / 3)
    assert experiments.unseen_success_energy(dict(unseen=[u(0.0, None, 9.0)])) is None
    assert (
        experiments.unseen_success(dict(unseen=[])) is None
        and experiments.unseen_success_energy(dict(unseen=[])) is None
    )


def test_holm_adjusts_p_values_step_down_by_hand():
    # sorted: 0.005 x 4 = 0.02; 0.01 x 3 = 0.03; 0.03 x 2 = 0.06; 0.04 x 1 = 0.04, raised to
    # the 0.06 before it
    assert experiments.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert experiments.holm([0.5, 0.6]) == [1.0, 1.0]  # 0.5 x 2 capped at 1; 0.6 raised to it
    p = experiments.holm([float("nan"), 0.02, 0.03])  # no test: not counted in m = 2
    assert math.isnan(p[0]) and p[1:] == pytest.approx([0.04, 0.04])
    assert experiments.smallest_p(5, 5) == pytest.approx(2 / 252) and experiments.smallest_p(
        5, 4
    ) == pytest.approx(1 / 126)


def test_a_variant_joins_the_ledgers_only_when_named_in_LEDGER(monkeypatch):
    """A variant added to GRID joins the grid, Table 3 and the report (ABLATION), but the ledgers'
    rows, and so the number of tests Holm corrects over, stay as they were until
    LEDGER names it too."""
    rows = lambda: [
        (claim, [r[:4] for r in rs])
        for claims in (experiments.ledger_claims(), experiments.general_claims())
        for claim, rs in claims
    ]
    before = rows()
    assert (
        sum(len(rs) for _, rs in before) == 81
    )  # the paper ledger's 67 rows (15 on selected policies, 12 against
    # the scripted controller), the general's 14 (4 against it)
    monkeypatch.setitem(
        ippo.VARIANTS, "PPO_NEW", dict(ippo.VARIANTS["PPO"])
    )  # a stand-in: PPO's flags
    monkeypatch.setitem(experiments.GRID, "PPO_NEW", experiments.GridVariant((3,)))
    for looks_up in (experiments.ledger, experiments.general):  # the modules that read them
        monkeypatch.setattr(looks_up, "ABLATION", experiments.ABLATION + ["PPO_NEW"])
    assert rows() == before
    for looks_up in (experiments.ledger, experiments.general):
        monkeypatch.setattr(looks_up, "LEDGER", experiments.LEDGER + ("PPO_NEW",))
    added = [(claim, r) for claim, rs in rows() for r in rs if "PPO_NEW" in r]
    assert [r for _, r in added] == [
        ("against PPO_NEW", 3, "IPPO", "PPO_NEW")
    ] * 2  # the paper and general ledgers


def test_the_front_readmes_verdict_table_is_the_committed_ledgers(tmp_path):
    """README.md's verdict table is verdict_table() of the committed runs (`python -m experiments
    verdicts` writes it), so it cannot drift from the ledgers; write_verdicts replaces only what
    lies between the marks."""
    table = experiments.verdict_table()
    readme = (HERE / "README.md").read_text()
    assert f"{experiments.VERDICTS[0]}\n{table}\n{experiments.VERDICTS[1]}" in readme
    rows = table.splitlines()[2:]
    assert len(rows) == 20 and rows[1].startswith(
        "| IPPO succeeds more often than DDPG (Table 5) | **reproduced"
    )
    assert rows[14].startswith(
        "| a learned policy beats the scripted controller: same inputs, no training (beyond the "
        "paper) | **inconclusive (at the ceiling: both succeed)** (5 of 16 rows); **the rule does "
        "better** (11 of 16 rows) | energy, relative % (Env 3): IPPO +145 ["
    )
    assert (
        "| **contradicted** (Env 1, Env 3); **inconclusive** (Env 2) | Env 3: wall time s"
        in rows[8]
    )
    assert rows[10].endswith(
        "| **the paper's size ruled out (the kit's level lower)** | Env 3: success % 0 [0, 0] "
        "(paper 66) |"
    )  # one number a claim: Env 3's last policies
    guided = "| [the guided comparison](results/guided/README.md) (from the scripted controller): "
    assert [r[: len(guided) + 3] for r in rows[-2:]] == [guided + "G1:", guided + "G2:"]
    assert all(len(r) < 330 for r in rows)  # short lines: every number stays in the report
    page = tmp_path / "README.md"
    page.write_text(f"before\n{experiments.VERDICTS[0]}\nold\n{experiments.VERDICTS[1]}\nafter\n")
    experiments.write_verdicts(page, "| a | b |")
    assert (
        page.read_text()
        == f"before\n{experiments.VERDICTS[0]}\n| a | b |\n{experiments.VERDICTS[1]}\nafter\n"
    )
    page.write_text("no marks\n")
    with pytest.raises(SystemExit, match="has no verdict table's marks"):
        experiments.write_verdicts(page, "| a | b |")


def test_ledger_bootstrap_interval_of_a_difference_by_hand():
    # a's resampled mean is 0, 0.5 or 1 (1/4, 1/2, 1/4), b's always 10: the difference's
    # 2.5 and 97.5 percentiles
    assert experiments.bootstrap_diff_ci([0.0, 1.0], [10.0, 10.0, 10.0]) == (-10.0, -9.0)
    # both sides resampled on their own: a difference of -1 or +1 has probability 1/16 each,
    # above 2.5 %
    assert experiments.bootstrap_diff_ci([0.0, 1.0], [0.0, 1.0]) == (-1.0, 1.0)
    assert all(
        math.isnan(v) for v in experiments.bootstrap_diff_ci([1.0], [0.0, 1.0])
    )  # one seed: no interval


def speed_record(success, first90=None, budget=500_000, wall=250.0, **s):
    """A run record with evaluations every 100k env steps: 0 % until first90, 95 % from there on."""
    x = np.arange(0, budget + 1, 100_000, dtype=float)
    y = np.where(x >= (first90 if first90 is not None else np.inf), 0.95, 0.0)
    return dict(
        s=dict(summary(success, s.pop("energy_J", None)), **s),
        evals=dict(env_steps=x, success_rate=y),
        meta=dict(env_steps=budget, wall_time_s=wall),
        unseen=[],
    )


def test_learning_speed_first_evaluation_at_90_area_and_falling_back_by_hand():
    r = dict(
        evals=dict(
            env_steps=np.array([0.0, 1e5, 2e5, 3e5, 4e5]),
            success_rate=np.array([0, 0.5, 0.9, 0.8, 1.0]),
        ),
        meta=dict(env_steps=400_000, wall_time_s=200.0),
    )
    ls = experiments.learning_speed(r)
    assert (
        ls["steps"] == 200_000
        and ls["reached"]
        and ls["seconds"] == pytest.approx(100.0)
        and ls["fell_back"]
    )
    # trapezoids of 100k steps: 0.25 + 0.70 + 0.85 + 0.90 = 2.70, times 100k, over the 400k budget
    assert ls["auc"] == pytest.approx(0.675)
    never = dict(
        evals=dict(env_steps=np.array([0.0, 1e5, 2e5]), success_rate=np.array([0, 0.5, 0.88])),
        meta=dict(env_steps=250_000, wall_time_s=80.0),
    )  # the last evaluation before the budget's end
    # never at 90 %: counted at the budget, 250k; (0.25 + 0.69) x 100k over 250k
    assert experiments.learning_speed(never) == dict(
        steps=250_000,
        reached=False,
        seconds=80.0,
        auc=pytest.approx(0.376),
        fell_back=False,
        measured_wall=False,
    )
    measured = dict(
        r, meta=dict(r["meta"], eval_wall_time_s=[0.0, 30.0, 70.0, 120.0, 200.0])
    )  # newer records
    assert (
        experiments.learning_speed(measured)["seconds"] == 70.0
        and experiments.learning_speed(measured)["measured_wall"]
    )
    ls = experiments.learning_speed(
        dict(never, meta=dict(never["meta"], eval_wall_time_s=[0.0, 30.0, 70.0]))
    )
    assert ls["seconds"] == 80.0 and ls["measured_wall"]  # never at 90 %: the whole run's wall time
    assert experiments.learning_speed(dict(evals=None)) is None
    (row,) = experiments.learning_speed_rows({(3, "PPO"): [r, never]})
    assert (
        row[:3] == (3, "PPO", 2)
        and row[3][0] == pytest.approx(0.225)
        and row[4][0] == pytest.approx(90.0)
    )
    assert row[5] == 1 and row[6][0] == pytest.approx((0.675 + 0.376) / 2) and row[7] == "1 of 1"


def test_the_ledger_against_the_scripted_controller_decides_by_the_seeds_interval_with_no_test():
    """Against the scripted controller (one value, no seeds): the effect is the seed mean minus its
    value (energy: relative), the interval the seed means' bootstrap interval shifted the same way;
    no p, no Holm; the rule does better where the interval lies wholly on the other side
    than the claim's."""
    rule = experiments.RULE
    by = {
        (1, "IPPO"): [
            speed_record(x, energy_J=e)
            for x, e in ((0.90, 8000), (0.92, 8400), (0.94, 7600), (0.96, 8000))
        ],
        (1, "PPO"): [speed_record(1.0, energy_J=e) for e in (3000, 3200, 2800, 3000)],
        (1, rule): [speed_record(1.0, energy_J=4000)],
    }
    rows = {r["comparison"]: r for r in experiments.ledger_rows(by)}
    success, energy = (
        rows[f"IPPO − {rule}, Env 1: success %"],
        rows[f"IPPO − {rule}, Env 1: energy, relative %"],
    )
    assert (
        success["effect"][0] == pytest.approx(93.0 - 100.0)
        and success["effect"][2] < 0
        and math.isnan(success["p"])
    )
    assert success["verdict"] == "the rule does better" and math.isnan(success["holm_p"])
    assert (
        energy["effect"][0] == pytest.approx(100.0) and energy["verdict"] == "the rule does better"
    )  # twice the energy
    ppo_energy = rows[f"PPO − {rule}, Env 1: energy, relative %"]
    assert (
        ppo_energy["effect"][0] == pytest.approx(-25.0) and ppo_energy["effect"][2] < 0
    )  # 3,000 against 4,000 J
    assert ppo_energy["verdict"] == "reproduced"
    assert (
        rows[f"PPO − {rule}, Env 1: success %"]["verdict"]
        == "inconclusive (at the ceiling: both succeed)"
    )
    no_rule = {k: v for k, v in by.items() if k[1] != rule}
    assert experiments.ledger_floor(experiments.ledger_rows(by)) == experiments.ledger_floor(
        experiments.ledger_rows(no_rule)
    )


def test_ledger_verdicts_holm_ceiling_direction_and_the_papers_own_values():
    """IPPO against PPO on Env 1 with six tests (success at the ceiling, energy, flight, smoothness,
    env steps and wall time to 90 %), DDPG on Env 2 and 3 (the paper's levels 70.5 and 66.0 % only):
    four tests at the smallest exact p, 2/252, get the Holm p 6 x 2/252 = 0.048 (the four smallest
    tie, each raised to the first). The four verdicts: reproduced (energy, 43.5 % less where the
    paper has 53.4 %: smaller than the paper's), contradicted (IPPO flies 45 % more), the paper's
    size ruled out (+9 points outside [-2.4, 0] at the ceiling; DDPG's 0 % against 70.5 %),
    inconclusive (smoothness)."""
    ippo_runs = [
        speed_record(
            1.0 - 0.04 * (i == 4),
            100_000,
            energy_J=e,
            success_mean_flight_length=30.0 + i,
            mean_smoothness=sm,
        )
        for i, (e, sm) in enumerate(
            zip((5000, 5100, 5200, 5300, 5400), (0.1, 0.3, 0.2, 0.4, 0.5), strict=True)
        )
    ]
    ppo_runs = [
        speed_record(1.0, f, energy_J=e, success_mean_flight_length=20.0 + i, mean_smoothness=sm)
        for i, (f, e, sm) in enumerate(
            zip(
                (200_000,) * 4 + (None,),
                (9000, 9100, 9200, 9300, 9400),
                (0.2, 0.4, 0.3, 0.5, 0.1),
                strict=True,
            )
        )
    ]
    by = {
        (1, "IPPO"): ippo_runs,
        (1, "PPO"): ppo_runs,
        (2, "DDPG"): [speed_record(0.0) for _ in range(3)],
        (3, "DDPG"): [speed_record(x) for x in (0.60, 0.64, 0.68, 0.72)],
    }
    rows = {r["comparison"]: r for r in experiments.ledger_rows(by)}
    energy, flight = (
        rows["IPPO − PPO, Env 1: energy, relative %"],
        rows["IPPO − PPO, Env 1: flight, relative %"],
    )
    speed = rows["IPPO − PPO, Env 1: M env steps to the first evaluation ≥ 90 %"]
    wall = rows["IPPO − PPO, Env 1: wall time s to the first evaluation ≥ 90 %"]
    assert (
        energy["effect"][0] == pytest.approx(100 * (5.2 / 9.2 - 1))
        and -46 < energy["effect"][1] < energy["effect"][2] < -41
    )
    assert energy["paper"] == pytest.approx(
        100 * (9.204 / 19.769 - 1), abs=1e-3
    )  # Table 4: 9.204 against 19.769 kJ
    assert energy["p"] == pytest.approx(2 / 252) and energy["holm_p"] == pytest.approx(6 * 2 / 252)
    assert (
        energy["verdict"] == "reproduced (smaller than the paper's)"
    )  # IPPO lower, as the paper says
    assert (
        flight["effect"][0] == pytest.approx(100 * (32 / 22 - 1))
        and flight["verdict"] == "contradicted"
    )
    assert speed["effect"][0] == pytest.approx(0.1 - 0.26) and speed["verdict"] == "reproduced"
    assert (
        wall["effect"][0] == pytest.approx(50 - 130) and wall["verdict"] == "reproduced"
    )  # 250 s x steps / 500k
    assert (
        speed["note"]
        == wall["note"]
        == "PPO: 1 of 5 seeds never reach 90 % (counted at the budget)"
    )
    smooth = rows["IPPO − PPO, Env 1: mean ‖a_t − a_t−1‖²"]
    assert smooth["p"] == 1.0 and smooth["verdict"] == "inconclusive" and smooth["paper"] is None
    success = rows["IPPO − PPO, Env 1: success %"]
    assert success["paper"] == pytest.approx(93.0 - 84.0) and success["effect"][
        1:
    ] == pytest.approx((-2.4, 0.0))
    assert (
        success["verdict"] == "the paper's size ruled out (at the ceiling)"
        and success["holm_p"] == 1.0
    )
    assert rows["IPPO − PPO, Env 2: success %"]["verdict"] == "inconclusive (no runs)"
    env2, env3 = (
        rows["DDPG − the paper (70.5), Env 2: success %"],
        rows["DDPG − the paper (66.0), Env 3: success %"],
    )
    assert env2["effect"] == (-70.5, -70.5, -70.5) and math.isnan(env2["p"])
    assert env2["verdict"] == "the paper's size ruled out (the kit's level lower)"
    assert (
        env3["effect"][0] == pytest.approx(0.0)
        and env3["verdict"] == "reproduced (the interval holds the paper's value)"
    )
    assert (
        rows["IPPO − the paper (93.0), Env 1: success %"]["verdict"]
        == "the paper's size ruled out (the kit's level higher)"
    )
    assert experiments.ledger_floor(list(rows.values())) == (
        pytest.approx(6 * 2 / 252),
        5,
    )  # 6 x 2/70 > 0.05
    one_side_high = experiments.ledger_rows(
        {
            (3, "IPPO"): [speed_record(1.0)] * 5,
            (3, "PPO_GRU"): [speed_record(x) for x in (1.0, 1.0, 0.9, 0.8, 1.0)],
        }
    )
    assert [r["verdict"] for r in one_side_high if r["p"] == r["p"]] == [
        "inconclusive"
    ]  # 100 against 94 %: no ceiling
    summary = dict((c, (v, x)) for c, v, x in experiments.ledger_summary(list(rows.values())))
    verdicts, numbers = summary["IPPO needs less energy than PPO (Table 4, successful episodes)"]
    assert (
        verdicts == "**reproduced (smaller than the paper's)** (Env 1); **inconclusive (no runs)** "
        "(Env 2, Env 3)"
    )
    assert numbers.startswith("energy, relative %: Env 1: -43.5 [")
    assert numbers.endswith("(paper -53.4), Holm p 0.048; Env 2: no runs; Env 3: no runs")
    verdicts, numbers = summary["DDPG succeeds in 82.6/70.5/66.0 % (Table 5)"]
    assert (
        numbers
        == "success %: Env 1: no runs; Env 2: 0 [0, 0] (paper 70.5); Env 3: 66 [62, 70] (paper 66)"
    )


def test_ledger_levels_hold_the_selected_policies_beside_the_last():
    """DDPG's Table 5 level on Env 1 with four seeds whose last policies never succeed and whose
    selected ones succeed 80-86 %: the last policy's 82.6 % is ruled out, the selected policy's mean
    83 % reproduces it. On Env 2 no run has a selected policy
    (a grid trained without --select-seed): that row shows nowhere in the summary."""
    best = lambda x: dict(speed_record(0.0), best=dict(summary=dict(success_rate=x)))
    by = {
        (1, "DDPG"): [best(x) for x in (0.80, 0.82, 0.84, 0.86)],
        (2, "DDPG"): [dict(speed_record(0.0), best=None)] * 3,
    }
    rows = {r["comparison"]: r for r in experiments.ledger_rows(by)}
    chosen = rows["DDPG − the paper (82.6), Env 1: success %, the selected policy"]
    assert (
        chosen["effect"][0] == pytest.approx(83.0 - 82.6) and chosen["where"] == "Env 1, selected"
    )
    assert chosen["verdict"] == "reproduced (the interval holds the paper's value)" and math.isnan(
        chosen["p"]
    )
    assert (
        rows["DDPG − the paper (82.6), Env 1: success %"]["verdict"]
        == "the paper's size ruled out (the kit's level lower)"
    )
    assert (
        rows["DDPG − the paper (70.5), Env 2: success %, the selected policy"]["verdict"]
        == "inconclusive (no runs)"
    )
    summary = dict((c, (v, x)) for c, v, x in experiments.ledger_summary(list(rows.values())))
    verdicts, numbers = summary["DDPG succeeds in 82.6/70.5/66.0 % (Table 5)"]
    assert verdicts == (
        "**the paper's size ruled out (the kit's level lower)** (Env 1, Env 2); **inconclusive "
        "(no runs)** (Env 3); **reproduced (the interval holds the paper's value)** "
        "(selected: Env 1)"
    )
    lo, hi = chosen["effect"][1:]
    assert 80 <= lo + 82.6 < 83 < hi + 82.6 <= 86
    assert numbers == (
        f"success % (the last policy; the selected): Env 1: 0 [0, 0]; 83 [{lo + 82.6:.3g}, "
        f"{hi + 82.6:.3g}] (paper 82.6); Env 2: 0 [0, 0] (paper 70.5); Env 3: no runs"
    )
    one = experiments.ledger_summary(experiments.ledger_rows({(3, "DDPG"): [best(0.7)]}))[
        -3
    ]  # one seed: no interval
    assert (
        one[2]
        == "success % (the last policy; the selected): Env 1: no runs; Env 2: no runs; Env 3: 0 "
        "[–, –]; 70 [–, –] (paper 66)"
    )


def test_table_5s_comparisons_test_the_selected_policies_beside_the_last():
    """IPPO against DDPG on Env 1, five seeds a side: the last policies 100 % against 0 %, the
    selected 100 % against 60-64 %. Each pair is its own test (complete separation, p = 2/252 each;
    Holm over the 2 tests with a value: the flight, energy and smoothness rows have none), so both
    are reproduced, the selected one by +38 points against the paper's +10.4: larger than the
    paper's. The summary shows the selected effect after the last one's."""
    run = lambda last, chosen: dict(
        speed_record(last), best=dict(summary=dict(success_rate=chosen))
    )
    by = {
        (1, "IPPO"): [run(1.0, 1.0)] * 5,
        (1, "DDPG"): [run(0.0, 0.60 + 0.01 * i) for i in range(5)],
    }
    rows = [
        r
        for r in experiments.ledger_rows(by)
        if r["claim"] == "IPPO succeeds more often than DDPG (Table 5)"
    ]
    last, chosen = (r for r in rows if r["effect"])
    assert (last["where"], chosen["where"]) == ("Env 1", "Env 1, selected")
    assert chosen["comparison"] == "IPPO − DDPG, Env 1: success %, the selected policy"
    assert chosen["effect"][0] == pytest.approx(100 - 62) and chosen["p"] == pytest.approx(2 / 252)
    assert chosen["test"] != last["test"] and chosen["holm_p"] == pytest.approx(2 * 2 / 252)
    assert chosen["verdict"] == last["verdict"] == "reproduced (larger than the paper's)"
    ((_, verdicts, numbers),) = [x for x in experiments.ledger_summary(rows)]
    lo, hi = chosen["effect"][1:]
    assert numbers.startswith(
        "success % (the last policy; the selected): Env 1: +100 [+100, +100] (paper +10.4), "
        f"Holm p 0.016; +38 [{lo:+.3g}, {hi:+.3g}], Holm p 0.016; Env 2: no runs"
    )
    assert verdicts.startswith("**reproduced (larger than the paper's)** (Env 1; selected: Env 1)")


def test_a_test_two_claims_share_counts_once_in_holm():
    """IPPO against PPO on Env 3's success is a row of Table 5's claim and of the ablation's: one
    test, one Holm p. With it, flight, env steps and wall time to 90 % (the same values on both
    sides: p = 1), Holm corrects over 4 tests, not 5: five seeds a side in complete separation,
    p = 2/252, Holm p 4 x 2/252; +40 points, larger than the paper's +14.9."""
    rows = experiments.ledger_rows(
        {
            (3, "IPPO"): [speed_record(0.9 + 0.01 * i) for i in range(5)],
            (3, "PPO"): [speed_record(0.5 + 0.01 * i) for i in range(5)],
        }
    )
    shared = [r for r in rows if r["comparison"] == "IPPO − PPO, Env 3: success %"]
    assert [r["where"] for r in shared] == ["Env 3", "against PPO"] and len(
        experiments.unique_tests(rows)
    ) == 4
    assert [r["holm_p"] for r in shared] == [pytest.approx(4 * 2 / 252)] * 2
    assert shared[0]["verdict"] == "reproduced (larger than the paper's)"
    assert [r["paper"] for r in shared] == [
        pytest.approx(85.7 - 70.8),
        85 - 70,
    ]  # Table 5; Fig. 13's curves


def test_ledger_verdicts_follow_the_holm_p_not_the_raw_p():
    """Four seeds a side, IPPO's energy below every PPO seed's: the exact p is 2/70 = 0.029 < 0.05,
    but Holm over the ledger's tests lifts it above 0.05, so the verdict is not reproduced (the
    paper's 53 % is outside the interval, so the paper's size is ruled out)."""
    ippo_runs = [
        speed_record(1.0, 100_000, energy_J=5000 + 100 * i, mean_smoothness=0.1 * i)
        for i in range(4)
    ]
    ppo_runs = [
        speed_record(1.0, 200_000, energy_J=9000 + 100 * i, mean_smoothness=0.1 * i)
        for i in range(4)
    ]
    rows = {
        r["comparison"]: r
        for r in experiments.ledger_rows({(1, "IPPO"): ippo_runs, (1, "PPO"): ppo_runs})
    }
    energy = rows["IPPO − PPO, Env 1: energy, relative %"]
    assert energy["p"] == pytest.approx(2 / 70) and energy["holm_p"] >= 0.05
    assert energy["verdict"] == "the paper's size ruled out"


def test_ledger_power_note_says_when_no_row_can_pass_holm():
    rows = [dict(p=2 / 252, seeds="5, 5", holm_p=28 * 2 / 252)] * 28 + [
        dict(p=float("nan"), seeds="5", holm_p=float("nan"))
    ]
    note = experiments.ledger_power_note(
        rows
    )  # 28 x 2/252 = 0.222; 7 a side: 28 x 2/3432 = 0.016 < 0.05, 6: 0.061
    assert (
        "corrects 28 tests" in note
        and "cannot" not in note
        and "no Holm p can fall below 0.222" in note
    )
    assert note.endswith("that takes at least 7 seeds a side.")
    assert "No row can be" not in experiments.ledger_power_note(
        rows[:5]
    )  # 5 x 2/252 = 0.040 < 0.05


def test_report_figures_read_the_exploring_share_from_the_runs_and_hold_every_path():
    assert (
        experiments.explore_share({"task": "learnable", "env_kwargs": ""})
        == env.TASKS["learnable"]["explore_starts"]
    )
    assert (
        experiments.explore_share({"task": "learnable", "env_kwargs": '{"explore_starts": 0.25}'})
        == 0.25
    )
    assert experiments.explore_share({"task": "paper", "env_kwargs": ""}) == 0.0
    path = lambda *z: [[1.0, 1.0, h] for h in z]
    assert experiments.path_ztop([path(0, 3.2)]) == 10.0  # at least the 10 m the paths mostly use
    assert (
        experiments.path_ztop([path(0, 3.2), path(0, 12.3, 0)]) == 15.0
    )  # the highest point of any path, rounded up
    assert experiments.path_ztop([path(20.0)]) == 20.0 and experiments.path_ztop([]) == 10.0


def test_report_keeps_the_first_seeds_policy_of_every_variant_on_each_map(tmp_path):
    recs = []
    for variant, env_id, seed, model in (
        ("PPO", 1, 101, True),
        ("PPO", 1, 100, True),
        ("DDPG", 3, 100, True),
        ("IPPO", 1, 100, False),
    ):  # IPPO's run without its model: nothing to keep
        d = tmp_path / "grid" / f"{variant}-e{env_id}-s{seed}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps(dict(variant=variant, env=env_id, seed=seed)))
        (d / "meta.json").write_text("{}")
        if model:
            (d / "model.pt").write_text(f"model of seed {seed}")
        recs.append(
            dict(
                dir=d,
                env=env_id,
                variant=variant,
                seed=seed,
                eval=dict(summary={}, episodes=[dict(success=1, path=[[5.0, 5.0, 0.0]])]),
            )
        )
    out = tmp_path / "report"
    out.mkdir()
    experiments.save_records(recs, out, policies=True)
    assert sorted(p.name for p in (out / "policies").iterdir()) == ["DDPG-env3", "PPO-env1"]
    assert (
        out / "policies" / "PPO-env1" / "model.pt"
    ).read_text() == "model of seed 100"  # the lowest seed
    assert not list((out / "runs").glob("*/model.pt")) and len(list((out / "runs").iterdir())) == 4
    line = experiments.policies_line(out)
    assert (
        line.startswith("the runs of seed 100 (the grid's first)")
        and "(DDPG-env3, PPO-env1)" in line
    )
    assert line.endswith(f"`python ippo.py eval --run {out}/policies/DDPG-env3` re-evaluates one")
    experiments.save_records(recs[:1], out, policies=True)  # again: the folder is replaced whole
    assert (out / "policies" / "PPO-env1" / "model.pt").read_text() == "model of seed 101"
    assert experiments.policies_line(tmp_path) == "no run with its model"


def test_general_grid_trains_each_cell_on_its_maps_seed_by_seed_and_tests_on_test_maps():
    """The general profile: IPPO and PPO on 1-64 training maps with half the seeds, the five
    ablation variants on fresh maps with all, IPPO and PPO on Env 1 and 2's classes with half;
    every run evaluated on the first 100 test maps."""
    g = experiments.grid("general", 4)
    kw = dict(g)
    assert (
        len(g) == 8 * 2 + 5 * 4 + 4 * 2
        and kw["IPPO-e3-m16-s101"]["maps"] == "16"
        and "IPPO-e3-m16-s102" not in kw
    )
    assert all(
        (k["heldout"], k["heldout_maps"], k["planner_resolution"]) == ("test", 100, 0.0)
        for k in kw.values()
    )
    for v in ("IPPO", "PPO"):
        assert sorted(
            k["env"]
            for k in kw.values()
            if (k["variant"], k["maps"], k["seed"]) == (v, "fresh", 100)
        ) == [1, 2, 3]
    assert sorted(
        {k["variant"] for k in kw.values() if k["maps"] == "fresh" and k["seed"] == 103}
    ) == sorted(experiments.ABLATION)
    seeds = [k["seed"] for _, k in g]
    assert seeds == sorted(seeds)  # seed by seed
    check_config(ippo.Config(**{k: v for k, v in kw["PPO-e3-m64-s100"].items()}))


def test_general_report_rates_each_episode_against_its_own_optimum_once_planned(tmp_path):
    """report --profile general: each test episode's optimum planned once (heldout_optima.csv),
    the energy ratio over the successful episodes, the records without paths, and the
    generalist's first-seed policy kept whole; a rebuild from the records gives the same tables."""
    cfg = ippo.Config(
        variant="PPO",
        env=3,
        maps="fresh",
        seed=100,
        steps=128,
        rollout=32,
        max_steps=10,
        eval_episodes=2,
        eval_every=64,
        heldout_maps=2,
        heldout="test",
        planner_resolution=0.0,
        progress=False,
    )
    ippo.train(cfg, out=tmp_path / "runs" / "PPO-e3-mfresh-s100")
    ippo.train(dataclasses.replace(cfg, seed=101), out=tmp_path / "runs" / "PPO-e3-mfresh-s101")
    fake = (
        tmp_path / "runs" / "IPPO-e3-mfresh-s100"
    )  # PPO's record as IPPO's, one episode a success at twice its optimum
    shutil.copytree(tmp_path / "runs" / "PPO-e3-mfresh-s100", fake)
    conf = json.loads((fake / "config.json").read_text())
    (fake / "config.json").write_text(
        json.dumps(dict(conf, variant="IPPO", gru=True, ou=True, attn=True))
    )
    held = json.loads((fake / "heldout.json").read_text())
    e = held["episodes"][1]
    optimum = plan_energy_optimal(
        make_map(3, seed=env.MAP_SEEDS["test"][0] + 1), 0.5, e["path"][0], e["goal"]
    )["energy_J"]
    e.update(success=True, energy_J=2 * optimum)
    held["summary"]["success_rate"] = 0.5
    (fake / "heldout.json").write_text(json.dumps(held))
    out = tmp_path / "report"
    experiments.main(
        ["report", "--profile", "general", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    )
    optima = list(csv.DictReader(open(out / "heldout_optima.csv")))
    assert len(optima) == 2 and float(optima[1]["optimum J at 0.5 m"]) == pytest.approx(
        optimum
    )  # 3 runs, 2 episodes
    rows = {
        r["variant (fresh maps, Env 3's class)"]: r
        for r in csv.DictReader(open(out / "general_ablation.csv"))
    }
    assert (
        float(rows["IPPO"]["energy / optimum (successes)"]) == pytest.approx(2.0)
        and rows["PPO"]["seeds"] == "2"
    )
    assert float(rows["IPPO"]["success % on test maps"]) == 50.0
    kept = json.loads((out / "runs" / "IPPO-e3-mfresh-s100" / "heldout.json").read_text())[
        "episodes"
    ][1]
    assert "path" not in kept and kept["start"] == e["path"][0]
    assert sorted(p.name for p in (out / "policies").iterdir()) == [
        "IPPO-fresh-env3",
        "PPO-fresh-env3",
    ]
    assert (out / "policies" / "PPO-fresh-env3" / "model.pt").is_file()
    again = tmp_path / "again"
    experiments.main(
        ["report", "--profile", "general", "--runs", str(out / "runs"), "--out", str(again)]
    )
    for name in ("general_ablation", "general_memorisation", "general_ledger", "heldout_optima"):
        assert (again / f"{name}.csv").read_text() == (out / f"{name}.csv").read_text()


@pytest.mark.parametrize("into_the_wall", [False, True])
def test_the_cost_to_go_potential_pays_gamma_phi_next_less_phi_and_reads_the_planners_energy(
    into_the_wall,
):
    """energy_levers' potential on two training maps of Env 3's class, gamma 0.9: every step the
    shaped reward exceeds the env's by gamma Phi(s') - Phi(s), Phi = -10 C* in kJ (C* at a start is
    the planner's energy from it to the goal), Phi(s') read on the map the step was on and 0 for a
    terminal state, and Phi(s) after a reset on the new episode's map. Random actions end in
    truncation; driving from an exploring start into the first wall ends in a collision, a
    terminal state."""
    kw = dict(
        env_id=3,
        num_envs=2,
        seed=3,
        maps=2,
        gamma=0.9,
        max_steps=6,
        explore_starts=float(into_the_wall),
        explore_air=0.0,
    )
    raw, shaped = AmphibiousEnv(**kw), energy_levers.LeverEnv(AmphibiousEnv(**kw), "potential", 0.9)
    (_, info), _ = raw.reset(seed=3), shaped.reset(seed=3)
    for i in range(2):
        m = raw.pool[raw.which[i]]
        want = (
            plan_energy_optimal(m, 0.5, np.round(info["position"][i] / 0.5) * 0.5, m.goal)[
                "energy_J"
            ]
            / 1000
        )
        assert shaped.phi_now[i] == pytest.approx(-10 * want, rel=1e-5)
    fields = shaped.fields  # C* in kJ per training map, checked against the planner above
    field = lambda pos, which: np.array(
        [
            -10
            * fields[w][
                tuple(np.clip(np.rint(p / 0.5).astype(int), 0, np.array(fields[w].shape) - 1))
            ]
            for p, w in zip(pos, which, strict=True)
        ]
    )
    phi, rng, ends = field(info["position"], raw.which), np.random.default_rng(0), []
    for _ in range(13):  # two episodes each, and the start of a third
        toward = np.zeros((2, 3))  # along the first wall's axis, towards the goal
        for i in range(2):
            m = raw.pool[raw.which[i]]
            toward[i, m.wall_axis[0]] = m.wall_sign[0]
        a = toward if into_the_wall else rng.uniform(-1, 1, (2, 3))
        which = raw.which.copy()
        _, r0, term, _, info = raw.step(a)
        _, r1, *_ = shaped.step(a)
        end = np.where(info["done"][:, None], info["final"]["position"], info["position"])
        assert r1 - r0 == pytest.approx(
            0.9 * np.where(term, 0.0, field(end, which)) - phi, abs=1e-6
        )
        phi = field(info["position"], raw.which)
        ends += term[info["done"]].tolist()
    assert (
        len(ends) >= 4 and into_the_wall in ends
    )  # the wall: some collisions; random actions: some time limits


class EpisodeStub:
    """One env whose every step ends an episode, succeeding as outcomes say: what
    energy_levers' price reads."""

    def __init__(self, outcomes):
        self.cfg, self.pool, self.which, self.outcomes = (
            env.EnvConfig(),
            [None],
            np.zeros(1, int),
            iter(outcomes),
        )

    def step(self, a):
        return (
            None,
            np.zeros(1),
            np.ones(1, bool),
            np.zeros(1, bool),
            dict(done=np.ones(1, bool), final=dict(success=np.array([next(self.outcomes)]))),
        )


def test_the_adapted_energy_price_follows_the_training_episodes_success():
    """energy_levers' lagrange lever on a stub env: +0.1 (1 - 0.9) per success, -0.1 x 0.9 per
    failure, never below 0, and the env's energy price set to it."""
    outcomes = [True] * 10 + [False] + [False] * 2
    lever = energy_levers.LeverEnv(EpisodeStub(outcomes), "lagrange", 0.995)
    prices = []
    for _ in outcomes:
        lever.step(None)
        prices.append(lever.price)
        assert lever.env.cfg.energy_cost == lever.price
    assert (
        prices[9] == pytest.approx(0.1) and prices[10] == pytest.approx(0.01) and prices[-1] == 0.0
    )
    lever = energy_levers.LeverEnv(EpisodeStub([True] * 2100), "lagrange", 0.995)
    for _ in range(2100):  # 0.01 a success: the ceiling of 20 after 2,000
        lever.step(None)
    assert lever.price == energy_levers.K_MAX == 20.0


@pytest.mark.parametrize("name, price", [("gated10", 10.0), ("gated20", 20.0)])
def test_the_gated_price_is_zero_until_half_of_the_last_100_episodes_succeed_then_stays(
    name, price
):
    """energy_levers' gated levers on a stub env: 60 failures, then successes; the price is 0
    through episode 109 (49 successes among the last 100) and the gated price from episode 110 (50
    of 100) on, also after 200 failures; the env's price follows it. gamma999_gated10 trains with
    gamma 0.999, the others 0.995."""
    outcomes = [False] * 60 + [True] * 50 + [False] * 200
    lever, prices = energy_levers.LeverEnv(EpisodeStub(outcomes), name, 0.995), []
    assert lever.price == 0.0
    for _ in outcomes:
        lever.step(None)
        prices.append(lever.env.cfg.energy_cost)
    assert prices[108] == 0.0 and prices[109] == price and set(prices[109:]) == {price}
    assert (
        lever.opened == 110 and lever.history[1] == (100, 0.0) and lever.history[-1] == (300, price)
    )
    assert [
        energy_levers.config("PPO", 3, 0, lever=n).gamma for n in ("gated10", "gamma999_gated10")
    ] == [0.995, 0.999]


def test_the_energy_levers_rule_needs_four_of_six_runs_at_the_goal_and_breaks_a_tie_by_the_lower_ratio():  # noqa: E501 (the test's name)
    """stage1_winner on hand-made metrics: a run is at the goal with success >= 90 % and ratio <=
    1.5 (89 % or 1.51 is not); a lever needs its six runs and 4 of them there; of two with 4, the
    lower mean ratio wins; a lever with 5 at the goal but one run missing is left out."""
    m = lambda success, ratio: dict(success=success, ratio=ratio)
    good, near = m(90.0, 1.5), [m(89.0, 1.2), m(95.0, 1.51), m(0.0, None)]
    assert energy_levers.at_goal(good) and not any(map(energy_levers.at_goal, near))
    three = {"a": [good] * 3 + near}
    assert energy_levers.stage1_winner(three) is None
    four = {"a": [m(90.0, 1.4)] * 4 + near[:2], "b": [m(99.0, 1.3)] * 4 + near[:2], "c": [good] * 5}
    assert energy_levers.stage1_winner(four) == "b"
    assert (
        energy_levers.stage1_winner({"a": four["a"], "b": four["b"][:5] + [m(50.0, 3.0)] * 1})
        == "a"
    )


def test_section20_picks_the_highest_mean_best_selection_and_says_when_none_reaches_half(
    tmp_path, capsys
):
    """section20.py on hand-made records: the rule reads the best select_success_rate of each run,
    averages a setting's six runs, gives a tie to the grid's setting, leaves settings with fewer
    runs out, and says "No setting reaches 50 %" only when no setting's three runs on a map
    average 50 % or more."""
    import section20

    def run(name, env_id, seed, curve, selected=0.0, last=0.0, prefix="ddpg20"):
        d = tmp_path / "runs" / f"{prefix}-{name}-e{env_id}-s{seed}"
        d.mkdir(parents=True)
        (d / "meta.json").write_text("{}")
        rows = [[k * 25000, 0, 0, 0, 0, 0, v, 0] for k, v in enumerate(curve)]
        (d / "evals.csv").write_text(
            "env_steps,a,b,c,d,e,select_success_rate,select_mean_return\n"
            + "\n".join(",".join(map(str, r)) for r in rows)
        )
        for f, v in (("eval_best.json", selected), ("eval.json", last)):
            (d / f).write_text(json.dumps(dict(summary=dict(success_rate=v))))

    for e, s in section20.RUNS:
        run("grid", e, s, [0.0, 0.4, 0.2], 0.3, 0.1)  # best 40 %
        run("ups4", e, s, [0.0, 0.2, 0.4])  # the same mean: the tie goes to the grid
        run("sigma0.1", e, s, [0.0, 0.48 if e == 1 else 0.2])  # 48 and 20: 34 %
        run("grid", e, s, [0.9], prefix="ddpg20twin")  # DDPG_TWIN: shown, not in the rule
    run("tau0.001", 1, 0, [1.0])  # one run only: shown, not in the rule
    section20.main([str(tmp_path / "runs")])
    out = capsys.readouterr().out
    assert "| grid | 6 | 40.0 | 30.0 | 10.0 |" in out and "| tau0.001 | 1 | 100.0 |" in out
    assert "| DDPG_TWIN, grid (beyond the plan's rule) | 6 | 90.0 |" in out
    assert "The rule picks: grid (40.0 %)" in out and "sigma0.1 48.0, 20.0" in out
    assert (
        "No setting reaches 50 % on either map" in out
        and (tmp_path / "fig_section20.png").stat().st_size > 10_000
    )
    for s in (0, 1, 2):  # three runs on Env 1 at 60 %: ups4 now wins, and reaches 50 % on Env 1
        (tmp_path / "runs" / f"ddpg20-ups4-e1-s{s}" / "evals.csv").write_text(
            "env_steps,select_success_rate\n0,0.6"
        )
    section20.main([str(tmp_path / "runs")])
    out = capsys.readouterr().out
    assert "The rule picks: ups4 (50.0 %)" in out and "No setting reaches" not in out


def test_confirm_report_tests_the_plans_three_hypotheses_with_holm_and_logs_the_missing_runs(
    tmp_path, monkeypatch
):
    """report --profile confirm on records whose test-map episodes are set by hand (two seeds a
    side): H1 and H3 are success differences, H2 the relative energy ratio over each episode's own
    optimum; Holm corrects over the three; a row says whether its interval excludes the plan's
    smallest effect; the report says which of the plan's runs are missing."""
    cfg = ippo.Config(
        variant="PPO",
        env=3,
        maps="fresh",
        seed=200,
        steps=128,
        rollout=32,
        max_steps=10,
        eval_episodes=2,
        eval_every=64,
        heldout_maps=2,
        heldout="test",
        planner_resolution=0.0,
        progress=False,
    )
    ippo.train(cfg, out=tmp_path / "base")
    optima = [
        plan_energy_optimal(
            make_map(3, seed=env.MAP_SEEDS["test"][0] + i), 0.5, e["path"][0], e["goal"]
        )["energy_J"]
        for i, e in enumerate(
            json.loads((tmp_path / "base" / "heldout.json").read_text())["episodes"]
        )
    ]
    flags = {
        v: {k: ippo.VARIANTS[v][k] for k in ("gru", "ou", "attn")} for v in experiments.CONFIRM
    }
    wins = {
        "IPPO": ((1, 1), (1, 1)),
        "PPO": ((1, 0), (0, 1)),
        "PPO_GRU": ((1, 1), (1, 0)),
    }  # per seed, per map
    ratio = {"IPPO": 2.0, "PPO": 4.0, "PPO_GRU": 3.0}
    for v, seeds in wins.items():
        for seed, success in zip((200, 201), seeds, strict=True):
            run = tmp_path / "runs" / f"{v}-e3-mfresh-s{seed}"
            shutil.copytree(tmp_path / "base", run)
            conf = json.loads((run / "config.json").read_text())
            (run / "config.json").write_text(
                json.dumps(dict(conf, variant=v, seed=seed, **flags[v]))
            )
            held = json.loads((run / "heldout.json").read_text())
            for e, ok, j in zip(held["episodes"], success, optima, strict=True):
                e.update(success=bool(ok), energy_J=ratio[v] * j)
            held["summary"]["success_rate"] = sum(success) / 2
            (run / "heldout.json").write_text(json.dumps(held))
    out = tmp_path / "report"
    experiments.main(
        ["report", "--profile", "confirm", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    )
    text = (out / "README.md").read_text()  # 6 of 48 runs: nothing but the progress is shown
    assert (
        "42 of the plan's 48 runs are missing" in text
        and "PLAN.md" in text
        and "Withheld until all" in text
    )
    assert not (out / "confirm_primary.csv").exists() and len(list((out / "runs").iterdir())) == 6
    ours = lambda: [
        line
        for line in experiments.verdict_table(confirm=tmp_path / "runs").splitlines()
        if "confirm" in line
    ]
    assert ours() == [
        "| [the confirmatory study](results/confirm/PLAN.md): every hypothesis of its plan | "
        "**none yet**: 6 of its 48 runs are in | – |"
    ]  # no verdict before the plan's runs are all in
    monkeypatch.setitem(
        experiments.PROFILES, "confirm", dict(experiments.PROFILES["confirm"], seeds=2)
    )
    experiments.main(
        ["report", "--profile", "confirm", "--runs", str(tmp_path / "runs"), "--out", str(out)]
    )
    assert (
        "Yes, except as logged here" in (out / "README.md").read_text()
        and "missing" not in (out / "README.md").read_text()
    )
    rows = list(csv.DictReader(open(out / "confirm_primary.csv")))
    assert [r["hypothesis"][:2] for r in rows] == ["H1", "H2", "H3"]
    h1, h2, h3 = rows
    assert float(h1["mean (first)"]) == 100.0 and float(h1["mean (second)"]) == 50.0
    effects = [float(r["effect [95 % interval]"]) for r in rows]
    assert effects == pytest.approx([50.0, -50.0, 25.0])  # H2: 100 (2 / 4 - 1) %
    assert [float(r["smallest effect of interest"]) for r in rows] == [5.0, -20.0, 5.0]
    assert [float(r["the paper's smallest effect"]) for r in rows] == [9.0, -33.0, 5.0]
    p = [float(r["p (permutation)"]) for r in rows]
    assert [float(r["Holm p (3 tests)"]) for r in rows] == pytest.approx(experiments.holm(p))
    assert h2["interval excludes it"] == "yes" and h2["verdict"].startswith(
        "the paper's size ruled out"
    )
    lines = ours()
    assert [line.split(" | ")[1] for line in lines] == [f"**{r['verdict']}**" for r in rows]
    assert lines[0].split(" | ")[2].startswith("success % on test maps +50 [")


sys.path.insert(0, str(HERE / ".ci"))
import sameness  # noqa: E402  (the runs trained at the grids' commits and their comparison)


@end_to_end
def test_runs_train_as_the_committed_grids_commits_did_on_this_machine(tmp_path):
    """The paper's path and the general study's, trained by the kit's code, give every record
    byte for byte as the code of the commits that trained the committed grids gives on this
    machine (.ci/sameness.py: the seven variants, Env 1-3, the default rollout, evaluations
    during training, the final evaluation with each episode's optimum, an unseen map, fresh maps
    and test maps). The commits' runs are cached per CPU signature and versions; the kit's and
    the commits' train side by side. Without git history: two trainings of one seed agree."""
    commits = sorted({c for c, _, _ in sameness.RUNS.values()})
    train = lambda out: subprocess.Popen(
        [PY, str(HERE / ".ci" / "sameness.py"), "train", "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
    )
    kit = train(tmp_path / "kit")
    if sameness.has_history(commits):
        references = {c: sameness.reference(c) for c in commits}
    else:
        import warnings

        warnings.warn(
            f"no git history holds {', '.join(commits)}: "
            "two trainings of the kit are compared instead",
            stacklevel=2,
        )
        again = train(tmp_path / "again" / "runs")
        assert again.wait() == 0, again.stderr.read()[-2000:]
        references = dict.fromkeys(commits, tmp_path / "again")
    assert kit.wait() == 0, kit.stderr.read()[-2000:]
    differences = sameness.check(tmp_path / "kit", references)
    assert not differences, (
        "the kit's code trains otherwise than the grids' commits:\n" + "\n".join(differences)
    )


def test_sameness_names_the_first_file_and_row_that_differ(tmp_path):
    want, got = tmp_path / "want", tmp_path / "got"
    for d, (row, energy) in ((want, ("1", "2.5")), (got, ("1", "2.75"))):
        d.mkdir()
        (d / "curve.csv").write_text(f"episode,energy_J\n{row},1.0\n2,{energy}\n")
        (d / "eval.json").write_text(
            json.dumps(dict(episodes=[dict(path=[[0, 0], [1, float(energy)]])]))
        )
    assert sameness.compare(got, want) == [
        ("curve.csv", "row 2: ['2', '2.75'] against ['2', '2.5']"),
        ("eval.json", ".episodes[0].path[1][1]: 2.75 against 2.5"),
    ]
    (got / "unseen.json").write_text("{}")
    assert sameness.compare(got, want)[-1] == ("unseen.json", "not in the reference")


def test_the_test_maps_are_solvable_and_only_through_the_air():
    """The general report counts a finite optimum for every test episode (heldout_optima.csv);
    here the first two test maps of each class on a coarse lattice: a path exists, and none on
    the ground alone (the cross-map walls cut every ground route)."""
    for c in (1, 2, 3):
        for m in env.maps_of(c, "test", 2):
            plan = plan_energy_optimal(m, 1.0)
            assert np.isfinite(plan["energy_J"]) and plan["flight_length"] > 0
            assert plan_energy_optimal(m, 1.0, ground_only=True)["path"] is None


def test_the_guided_profile_is_the_plans_runs_and_the_exploratory_profile_on_the_other_classes():
    """grid("guided"): IPPO and PPO with the residual (--guide residual --log-std-init -3) on 64
    training maps; on Env 3's class seeds 300-319 and 1,000 test maps (the plan's 40 runs), on Env 1
    and Env 2's classes seeds 300-303 and 100 test maps."""
    g = dict(experiments.grid("guided"))
    e3 = sorted(k for k, kw in g.items() if kw["env"] == 3)
    assert len(g) == 56 and len(e3) == 40 and experiments.guided_planned() == set(e3)
    assert {kw["seed"] for kw in g.values() if kw["env"] == 3} == set(range(300, 320))
    assert {kw["seed"] for kw in g.values() if kw["env"] != 3} == set(range(300, 304))
    assert {(kw["env"], kw["heldout_maps"]) for kw in g.values()} == {(3, 1000), (1, 100), (2, 100)}
    kw = g["IPPO-e3-m64-s300"]
    assert (kw["guide"], kw["log_std_init"], kw["maps"], kw["heldout"], kw["steps"]) == (
        "residual",
        -3.0,
        "64",
        "test",
        500_000,
    )


def test_the_guided_plans_verdicts_name_the_better_side_or_equivalence_within_the_sesoi():
    """guided_verdict: Holm p < 0.05 names IPPO better or worse by the endpoint's good side (more
    success, less energy); otherwise the interval within +- the smallest effect of interest is
    equivalent, anything else inconclusive."""
    row = lambda effect, lo, hi, holm, sign=+1: dict(
        effect=(effect, lo, hi), holm_p=holm, sign=sign
    )
    v = experiments.guided_verdict
    assert v(row(3.0, 1.0, 5.0, 0.01), 2.0) == "IPPO better"
    assert v(row(-3.0, -5.0, -1.0, 0.01), 2.0) == "IPPO worse"
    assert v(row(4.0, 1.0, 7.0, 0.01, sign=-1), 3.0) == "IPPO worse"  # more energy
    assert v(row(0.5, -1.5, 1.9, 0.4), 2.0) == "equivalent"
    assert v(row(0.5, -2.5, 1.9, 0.4), 2.0) == "inconclusive"
    assert v(row(0.5, float("nan"), float("nan"), 1.0), 2.0).startswith("inconclusive")


def test_guided_report_tests_g1_and_g2_with_holm_and_sets_the_controller_beside(
    tmp_path, monkeypatch
):
    """report --profile guided on residual records whose test-map episodes are set by hand (two
    seeds a side): G1 the success difference, G2 the relative energy ratio over each episode's own
    optimum, Holm over the two; the controller's rows are exploratory; nothing but the progress
    before all of the plan's runs are in."""
    cfg = ippo.Config(
        variant="PPO",
        env=3,
        maps="64",
        seed=300,
        steps=128,
        rollout=32,
        max_steps=10,
        eval_episodes=2,
        heldout_maps=2,
        heldout="test",
        planner_resolution=0.0,
        progress=False,
        **experiments.GUIDED_SETTINGS,
    )
    ippo.train(cfg, out=tmp_path / "base")
    optima = [
        plan_energy_optimal(
            make_map(3, seed=env.MAP_SEEDS["test"][0] + i), 0.5, e["path"][0], e["goal"]
        )["energy_J"]
        for i, e in enumerate(
            json.loads((tmp_path / "base" / "heldout.json").read_text())["episodes"]
        )
    ]
    flags = {v: {k: ippo.VARIANTS[v][k] for k in ("gru", "ou", "attn")} for v in experiments.GUIDED}
    wins = {"IPPO": ((1, 1), (1, 1)), "PPO": ((1, 0), (0, 1))}  # per seed, per map
    ratio = {"IPPO": 1.1, "PPO": 1.0}
    for v, seeds in wins.items():
        for seed, success in zip((300, 301), seeds, strict=True):
            run = tmp_path / "runs" / f"{v}-e3-m64-s{seed}"
            shutil.copytree(tmp_path / "base", run)
            conf = json.loads((run / "config.json").read_text())
            (run / "config.json").write_text(
                json.dumps(dict(conf, variant=v, seed=seed, **flags[v]))
            )
            held = json.loads((run / "heldout.json").read_text())
            for e, ok, j in zip(held["episodes"], success, optima, strict=True):
                e.update(success=bool(ok), energy_J=ratio[v] * j)
            held["summary"]["success_rate"] = sum(success) / 2
            (run / "heldout.json").write_text(json.dumps(held))
    out, none = tmp_path / "report", tmp_path / "no-scratch"
    experiments.report_guided(tmp_path / "runs", out, scratch=none)
    text = (out / "README.md").read_text()
    assert "36 of the plan's 40 runs are missing" in text and "Withheld until all" in text
    assert not (out / "guided_primary.csv").exists()
    monkeypatch.setitem(
        experiments.PROFILES, "guided", dict(experiments.PROFILES["guided"], seeds=2)
    )
    experiments.report_guided(tmp_path / "runs", out, scratch=none)
    rows = list(csv.DictReader(open(out / "guided_primary.csv")))
    assert [r["hypothesis"][:2] for r in rows] == ["G1", "G2"]
    g1, g2 = rows
    assert float(g1["mean (IPPO)"]) == 100.0 and float(g1["mean (PPO)"]) == 50.0
    assert float(g2["effect [95 % interval]"]) == pytest.approx(10.0)  # 100 (1.1 / 1.0 - 1) %
    p = [float(r["p (permutation)"]) for r in rows]
    assert [float(r["Holm p (2 tests)"]) for r in rows] == pytest.approx(experiments.holm(p))
    assert [r["the plan's verdict"] for r in rows] == ["inconclusive", "inconclusive"]
    rule = list(csv.DictReader(open(out / "guided_rule.csv")))
    assert [r["comparison"][:18] for r in rule] == ["IPPO − SCRIPTED, E"] * 2 + [
        "PPO − SCRIPTED, En"
    ] * 2  # Env 3 only: no run on the other classes
    assert float(rule[0]["the controller"]) == 0.0  # 10 steps: it never arrives
    assert rule[0]["verdict"] == "reproduced" and float(rule[0]["effect [95 % interval]"]) == 100
    variants = (out / "guided_variants.md").read_text()
    assert "SCRIPTED" in variants and (out / "fig_guided.png").stat().st_size > 10_000


def test_the_guided_sections_records_are_slimmed_to_what_its_table_reads(tmp_path):
    """results/study/guided.py slim: each episode's path in heldout.json and eval.json becomes its
    start, curve.csv becomes curve.csv.gz (the same bytes inside, the same archive each time), and
    the section's table reads the same metrics from the slim record."""
    import gzip

    import guided

    run = tmp_path / "guided23-residual-PPO-e3-s0"
    run.mkdir()
    episode = lambda ok, k: dict(
        success=ok, energy_ratio=1.0 + k, flight_length=2.0 * k, path=[[k, 1.0, 0.0], [2.0, 2.0, 0]]
    )
    for name in ("heldout.json", "eval.json"):
        (run / name).write_text(json.dumps(dict(episodes=[episode(1, 0), episode(0, 1)])))
    (run / "curve.csv").write_text("episode,return\n1,2.5\n")
    before = guided.run_metrics(run)
    guided.slim(tmp_path)
    held = json.loads((run / "heldout.json").read_text())["episodes"]
    assert [e.get("path") for e in held] == [None, None] and [e["start"] for e in held] == [
        [0, 1.0, 0.0],
        [1, 1.0, 0.0],
    ]
    assert guided.run_metrics(run) == before == dict(success=50.0, ratio=1.0, flight=0.0)
    assert gzip.decompress((run / "curve.csv.gz").read_bytes()) == b"episode,return\n1,2.5\n"
    first = (run / "curve.csv.gz").read_bytes()
    (run / "curve.csv").write_text("episode,return\n1,2.5\n")
    guided.slim(tmp_path)
    assert (run / "curve.csv.gz").read_bytes() == first and not (run / "curve.csv").exists()
