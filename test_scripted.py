"""Tests of scripted.py, the scripted LiDAR controller: on hand-built maps (a wall, a cylinder), its
reading of the observation only, the zero state, and a short run on validation maps against the
lattice optimum."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import ippo
from env import LIDAR_ANGLES, AmphibiousEnv, Map
from scripted import (
    BUDGET,
    COS,
    FRONT,
    FRONT_DOWN,
    FRONT_LEFT,
    FRONT_RIGHT,
    RAYS,
    SIN,
    STARTED,
    THRESHOLDS,
    WASTE,
    ScriptedController,
)

WALL_X, WALL_T, WALL_H = (
    20.0,
    0.5,
    1.5,
)  # the hand-built wall: x from 20 to 20.5 m, across the map, 1.5 m high


def world(boxes=(), cylinders=(), walls=(), start=(5.0, 25.0, 0.0), goal=(45.0, 25.0, 0.0)):
    """One robot on a hand-built map, the learnable task (the trainer's observation) without
    jitter."""
    m = Map(boxes, cylinders, walls, start=start, goal=goal, name="hand-built")
    return AmphibiousEnv(
        env_id=m,
        num_envs=1,
        seed=0,
        task="learnable",
        start_jitter=0.0,
        goal_jitter=0.0,
        explore_starts=0.0,
    )


def memory(heading_deg, waste=0.0, budget=5.0):
    """A started robot's memory row: its heading, no deviation, the waste so far and its budget, not
    climbing."""
    row = torch.zeros(1, ScriptedController.state_size)
    row[0, [STARTED, COS, SIN, WASTE, BUDGET]] = torch.tensor(
        [
            1.0,
            math.cos(math.radians(heading_deg)),
            math.sin(math.radians(heading_deg)),
            waste,
            budget,
        ]
    )
    return row


def episode(env, ctl):
    """One episode: its positions (T + 1, 3), final totals and flags, and the observations and
    actions (T, ...)."""
    obs, info = env.reset(seed=0)
    state = torch.zeros(1, ctl.state_size)
    path, observations, actions = [info["position"][0].copy()], [], []
    while True:
        a, _, state = ctl(torch.as_tensor(obs), state)
        observations.append(obs.copy())
        actions.append(a.numpy().copy())
        obs, _, _, _, info = env.step(a.numpy())
        if info["done"][0]:
            path.append(info["final"]["position"][0].copy())
            return (
                np.array(path),
                {k: v[0] for k, v in info["final"].items()},
                np.array(observations),
                np.array(actions),
            )
        path.append(info["position"][0].copy())


@pytest.fixture(scope="module")
def over_the_wall():
    env = world(boxes=[(WALL_X, 0, 0, WALL_X + WALL_T, 50, WALL_H)], walls=[0])
    return episode(env, ScriptedController.for_env(env))


def test_rays_are_named_in_env_order():
    """The controller's ray names match env.LIDAR_ANGLES (azimuth, elevation in the heading
    frame)."""
    az, el = np.degrees(LIDAR_ANGLES).T
    assert len(RAYS) == len(LIDAR_ANGLES)
    assert (az[FRONT], el[FRONT]) == (0, 0) and (az[FRONT_DOWN], el[FRONT_DOWN]) == (
        0,
        -45,
    )
    assert (az[FRONT_LEFT], el[FRONT_LEFT]) == (45, 0) and (
        az[FRONT_RIGHT],
        el[FRONT_RIGHT],
    ) == (
        -45,
        0,
    )


def test_a_wall_ahead_makes_it_climb_no_higher_than_it_must(over_the_wall):
    """A wall across the map: the robot reaches the goal over it, topping it by at most one climb
    step."""
    path, final, _, _ = over_the_wall
    assert final["success"] and not final["collision"]
    top = path[:, 2].max()
    assert WALL_H < top <= WALL_H + THRESHOLDS["climb_step"] + 1e-6, top
    # one hop: up at the wall's near face (within 1 m of it), and a flight of about 1.5 + 0.5 + 1.5
    # * sqrt(2) m (up, across, down along the front-down ray), less the 0.2 m up and the 0.2 m down
    # at ground cost
    flying = path[:, 2] > 0.2
    assert np.count_nonzero(flying[1:] & ~flying[:-1]) == 1
    assert WALL_X - 1.0 < path[np.argmax(flying), 0] <= WALL_X
    t = THRESHOLDS
    least = (WALL_H - 0.2) * (1 + math.sqrt(2)) + WALL_T
    most = (
        (WALL_H + t["climb_step"] - 0.2) * (1 + math.sqrt(2))
        + t["margin"]
        + WALL_T
        + t["level_step"]
    )
    assert least < final["flight_length"] <= most, (least, final["flight_length"], most)


def test_over_a_wall_it_comes_down_once_the_way_is_clear(over_the_wall):
    """Past the wall's far face the robot descends at once: on the floor within the wall's height +
    0.3 m of it."""
    path, _, _, _ = over_the_wall
    far = WALL_X + WALL_T
    floor = path[:, 2] < 1e-6  # (a landing leaves z within float32 rounding of 0)
    down = np.flatnonzero((path[:, 0] > far) & floor)[
        0
    ]  # the first point on the floor past the wall
    assert path[:down, 2].max() > WALL_H  # it had been over the wall
    assert 0 < path[down, 0] - far <= WALL_H + 0.3, path[down, 0] - far
    assert floor[down:].all()  # and stays on the ground


def test_a_cylinder_ahead_makes_it_drive_round_on_the_ground():
    """A 3 m high cylinder of radius 2 m on the straight line: round it on the ground, no flight,
    little detour."""
    env = world(cylinders=[(25.0, 25.0, 2.0, 0.0, 3.0)])
    path, final, _, _ = episode(env, ScriptedController.for_env(env))
    assert final["success"] and not final["collision"]
    assert path[:, 2].max() == 0.0 and final["flight_length"] == 0.0
    assert np.abs(path[:, 1] - 25.0).max() > 2.0  # it went round, not through
    assert final["path_length"] < 1.05 * 40.0, final["path_length"]


def test_it_goes_round_on_the_short_side():
    """A 12 m long box across the straight line, 2 m of it on the right, 10 m on the left: round its
    right end (the side whose front-diagonal ray reads longer), on the ground, with little
    detour."""
    env = world(boxes=[(20.0, 23.0, 0.0, 20.5, 35.0, 2.0)])
    path, final, _, _ = episode(env, ScriptedController.for_env(env))
    assert final["success"] and final["flight_length"] == 0.0
    assert path[:, 1].min() < 23.0 and path[:, 1].max() < 25.5
    assert final["path_length"] < 1.05 * 40.0, final["path_length"]


def test_the_waste_is_the_path_less_its_progress_and_an_open_way_forgets_it():
    """The detour's waste (rule 3's budget): a 1 m step sideways to the goal adds 1 m; on the open
    way to the goal the robot drives and the waste returns to 0. The observations are env.py's with
    the last step's velocity set."""
    env = world(cylinders=[(7.5, 25.0, 1.0, 0.0, 3.0)])  # the way to the goal blocked 1.5 m ahead
    ctl = ScriptedController.for_env(env)
    velocity = slice(3, 6)  # (env.obs_layout: position, velocity, ...)
    obs = env.reset(seed=0)[0].copy()
    obs[0, velocity] = (
        np.array([0.0, 1.0, 0.0]) / env.obs_scale[velocity]
    )  # the last step: 1 m to the left
    _, _, state = ctl(torch.as_tensor(obs), memory(90.0))
    assert float(state[0, WASTE]) == pytest.approx(1.0, abs=1e-6)
    open_env = world()
    obs = torch.as_tensor(open_env.reset(seed=0)[0])
    a, _, state = ctl(obs, memory(0.0, waste=4.0))  # heading at the goal, 4 m wasted
    assert float(a[0, 0]) == pytest.approx(1.0) and float(state[0, WASTE]) == 0.0


def test_it_reads_the_observation_only():
    """Built from an object holding only obs_scale, obs_layout and cfg, fed the observations
    recorded on one map, it answers with the same actions, byte for byte, as the controller that
    drove there; and as one built for another map (Env 3's paper map). No map is ever consulted."""
    env = world(
        boxes=[(WALL_X, 0, 0, WALL_X + WALL_T, 50, WALL_H)],
        cylinders=[(12.0, 24.0, 1.0, 0.0, 2.0)],
        walls=[0],
    )
    _, final, observations, actions = episode(env, ScriptedController.for_env(env))
    assert final["success"] and len(actions) > 50
    bare = SimpleNamespace(obs_scale=env.obs_scale.copy(), obs_layout=env.obs_layout, cfg=env.cfg)
    other = AmphibiousEnv(env_id=3, num_envs=1, seed=1, task="learnable")
    for ctl in (ScriptedController.for_env(bare), ScriptedController.for_env(other)):
        state, replayed = torch.zeros(1, ctl.state_size), []
        for o in observations:
            a, _, state = ctl(torch.as_tensor(o), state)
            replayed.append(a.numpy())
        assert np.array(replayed).tobytes() == actions.tobytes()
    assert list(ScriptedController.for_env(bare).parameters()) == []


def test_the_zero_state_means_heading_to_the_goal():
    """A zero state row begins an episode: the LiDAR is taken to point at the goal (env.py's reset),
    so on open ground the first action drives at the goal at full speed; a remembered heading
    elsewhere makes it look first."""
    env = world(
        goal=(45.0, 25.0 + 40.0 * math.tan(math.radians(30)), 0.0)
    )  # the goal at 30 degrees
    ctl = ScriptedController.for_env(env)
    obs = torch.as_tensor(env.reset(seed=0)[0])
    a, _, state = ctl(obs, torch.zeros(1, ctl.state_size))
    assert math.degrees(math.atan2(a[0, 1], a[0, 0])) == pytest.approx(30.0, abs=1e-4)
    assert float(torch.linalg.norm(a)) == pytest.approx(1.0, abs=1e-6) and a[0, 2] == 0
    assert math.degrees(math.atan2(state[0, SIN], state[0, COS])) == pytest.approx(30.0, abs=1e-4)
    a, _, kept = ctl(obs, memory(120.0))  # heading 120 deg
    assert float(torch.linalg.norm(a)) == pytest.approx(
        THRESHOLDS["look_step"], rel=1e-3
    )  # a look, toward 30 deg
    assert math.degrees(math.atan2(a[0, 1], a[0, 0])) == pytest.approx(30.0, abs=1e-3)
    assert math.degrees(math.atan2(kept[0, SIN], kept[0, COS])) == pytest.approx(
        120.0, abs=1e-4
    )  # no step yet: kept


def test_a_short_run_on_validation_maps():
    """The kit's protocol (ippo.evaluate on the evaluation env of 6 validation maps of Env 3's
    class, one episode each, against the lattice optimum at 0.5 m): every episode succeeds, at most
    1.15 x the optimum's energy on average (on 200 validation maps: 0.98)."""
    cfg = ippo.Config(**ippo.VARIANTS["PPO"], env=3, heldout="validation", heldout_maps=6)
    env = ippo.make_env(cfg, 6, cfg.eval_seed, evaluation=True, heldout=True)
    ev = ippo.evaluate(
        ScriptedController.for_env(env),
        env,
        cfg.eval_seed,
        torch.device("cpu"),
        planner_resolution=0.5,
    )
    assert ev["summary"]["success_rate"] == 1.0
    assert ev["summary"]["success_mean_energy_ratio"] <= 1.15, [
        e["energy_ratio"] for e in ev["episodes"]
    ]


class ZeroPolicy(torch.nn.Module):
    """A residual policy that corrects nothing."""

    state_size = 0

    def forward(self, obs, state):
        return torch.zeros(len(obs), 3), None, state


def test_a_zero_residual_drives_as_the_controller_does_and_its_memory_restarts_with_each_episode():
    """--guide residual: make_env wraps the env in ResidualEnv; a zero correction gives the
    controller's paths bit for bit on 4 validation maps (every episode a success), and where an
    episode ends (3 steps here) the controller starts the next with a zero memory."""
    import dataclasses

    from scripted import ResidualEnv

    cfg = ippo.Config(env=3, heldout="validation", heldout_maps=4, guide="residual")
    plain = ippo.make_env(
        dataclasses.replace(cfg, guide=""),
        4,
        cfg.eval_seed,
        evaluation=True,
        heldout=True,
    )
    wrapped = ippo.make_env(cfg, 4, cfg.eval_seed, evaluation=True, heldout=True)
    assert (
        isinstance(wrapped, ResidualEnv)
        and wrapped.num_envs == 4
        and wrapped.obs_dim == plain.obs_dim + 3
        and wrapped.obs_layout[-1] == ("guide", 3)
    )
    obs, _ = wrapped.reset(seed=cfg.eval_seed)
    first, _, _ = ScriptedController.for_env(plain)(torch.as_tensor(obs[:, :-3]))
    assert np.array_equal(obs[:, -3:], first.numpy())  # the policy sees what it corrects
    cpu = torch.device("cpu")
    alone = ippo.evaluate(ScriptedController.for_env(plain), plain, cfg.eval_seed, cpu)
    corrected = ippo.evaluate(ZeroPolicy(), wrapped, cfg.eval_seed, cpu)
    assert [e["path"] for e in corrected["episodes"]] == [e["path"] for e in alone["episodes"]]
    assert corrected["summary"]["success_rate"] == 1.0
    short = ippo.make_env(
        dataclasses.replace(cfg, max_steps=3), 4, 0, evaluation=True, heldout=True
    )
    seen = []  # the memory each controller call starts from

    class Spy(ScriptedController):
        def forward(self, obs, state=None):
            seen.append(state.clone())
            return super().forward(obs, state)

    short.controller = Spy.for_env(plain)
    short.reset(seed=0)
    for t in range(3):
        _, _, _, truncated, _ = short.step(np.zeros((4, 3)))
        assert truncated.all() == (t == 2)
    # the reset, two steps, the truncated episode's last observation (its guide, to bootstrap
    # from), the next episode's first: a zero memory
    assert [float(m[:, STARTED].sum()) for m in seen] == [0.0, 4.0, 4.0, 4.0, 0.0]


def test_a_correction_turns_and_stretches_a_move_in_the_headings_frame():
    """corrected(): zero leaves a move bit for bit; a0 = 1 turns a horizontal move by 15 degrees
    and a1 = 1 makes it 1.5 times as long; a climb stays straight up whatever a0 and a1 say (a
    sideways part would turn the LiDAR), and a2 = -1 halves it; actions beyond 1 count as 1."""
    from scripted import STRETCH, TURN, corrected

    base = np.array([[0.6, 0.0, 0.0], [0.0, 0.0, 0.05], [1e-5, 0.0, 0.0]])
    assert np.array_equal(corrected(base, np.zeros((3, 3))), base)
    turned = corrected(base, np.tile([1.0, 1.0, -1.0], (3, 1)))
    assert math.degrees(math.atan2(turned[0, 1], turned[0, 0])) == pytest.approx(15.0)
    assert np.linalg.norm(turned[0]) == pytest.approx(0.6 * (1 + STRETCH))
    assert turned[1].tolist() == [0.0, 0.0, 0.025]
    assert np.linalg.norm(turned[2]) == pytest.approx(1.5e-5)  # a look stays a look
    assert np.array_equal(corrected(base, np.full((3, 3), 7.0)), corrected(base, np.ones((3, 3))))
    assert TURN == pytest.approx(math.radians(15.0))


def test_the_controller_survives_small_corrections_in_the_headings_frame_only():
    """On 6 validation maps of Env 3's class: Gaussian corrections of 0.05 (the residual runs'
    initial std) through corrected() keep every episode successful; the same noise added to the
    action, scaled by each move's length, leaves none successful."""
    from scripted import corrected

    cfg = ippo.Config(env=3, heldout="validation", heldout_maps=6)
    rng = np.random.default_rng(0)

    class Noisy(torch.nn.Module):
        state_size = ScriptedController.state_size

        def __init__(self, env, framed):
            super().__init__()
            self.controller, self.framed = ScriptedController.for_env(env), framed

        def forward(self, obs, state):
            base, _, state = self.controller(obs, state)
            d, a = base.double().numpy(), 0.05 * rng.standard_normal((len(obs), 3))
            out = corrected(d, a) if self.framed else d + np.linalg.norm(d, axis=1)[:, None] * a
            return torch.as_tensor(out), None, state

    rates = []
    for framed in (True, False):
        env = ippo.make_env(cfg, 6, cfg.eval_seed, evaluation=True, heldout=True)
        ev = ippo.evaluate(Noisy(env, framed), env, cfg.eval_seed, torch.device("cpu"))
        rates.append(ev["summary"]["success_rate"])
    assert rates == [1.0, 0.0]
