"""scripted.py: a scripted LiDAR controller, the "simplest thing that could work" baseline (beyond
the paper).

It reads the observation only (env.py's §4.1.1 state: position, velocity, goal offset and distance,
the 11 rays in the heading frame), never the map, and keeps a little memory per robot. The robot is
a point and a ray that reads r metres says the segment along it is free for r metres, so each move
runs along a ray and stops `margin` short of what the ray sees; the exceptions are the looks (1e-5
m), the climbs (straight up: in env.py obstacles stand on the floor) and, if the way ahead is short,
the last 0.2 m of a landing (straight down). The heading, where the LiDAR points, is the direction
of the last horizontal step, so a step of 1e-5 m turns the LiDAR any way at the cost of a time step
only: a look. The rules, in order:

  On the ground
  1. Look where you want to go: toward the goal, or `deviation` off it while going round an
     obstacle.
  2. If the front ray is clear (for `block` m toward the goal, or to the goal if nearer; `clear` m
     on a deviation), drive along it (<= 1 m), then look one `notch` back toward the goal.
  3. If not, look one notch further out, on the side whose front-diagonal ray is the longer. Going
     round wastes ground (the path driven less its progress toward the goal); once the detour has
     wasted `waste` m (`waste_wall` m if, when the robot last looked at the goal, three neighbouring
     horizontal rays ended on one straight line at least `wall_span` long: a wall, likely to run
     on), or no direction within `max_turn` of the goal is clear, fly over: face the goal, drive up
     to `margin` from the obstacle, climb. Eq. 1 charges flight only to a segment with an end above
     flight_z, so the first 0.2 m up cost ground energy: climb to just below flight_z first.
  In the air
  4. Climb (in steps of `climb_step`) while the front ray is short: the robot tops the obstacle by
     at most a step.
  5. Fly level (in steps of `level_step`) while the front-down ray (45 degrees down) sees something.
  6. Then descend along the front-down ray, clear down to the floor: to just below flight_z, the
     rest at ground cost.

The memory (state_size floats per robot): started, the heading's cos and sin, the deviation, the
waste so far, the waste budget, climbing. A zero row (Actor.reset_state's convention) begins an
episode: the heading is then the direction to the goal, as env.py's reset sets it. The thresholds
(THRESHOLDS) were chosen on validation maps only (200 of each class): 100 % success, 0.96/0.94/0.98
x the lattice optimum's energy on classes 1/2/3 (below 1: the lattice's optimum is no strict bound,
planner.py; off the lattice a path is shorter, and a hop tops a wall by a climb step, not by the
lattice's 0.5 m).
"""

import math

import numpy as np
import torch
from torch import nn

# The rays in env.LIDAR_ANGLES's order, by name (azimuth, elevation there).
RAYS = (
    "front",
    "left",
    "right",
    "front-left",
    "front-right",
    "front-up",
    "front-down",
    "front-upper-left",
    "front-upper-right",
    "front-lower-left",
    "front-lower-right",
)
FRONT, FRONT_LEFT, FRONT_RIGHT, FRONT_DOWN = (
    RAYS.index(k) for k in ("front", "front-left", "front-right", "front-down")
)
# The horizontal rays, left to right.
FAN = [RAYS.index(k) for k in ("left", "front-left", "front", "front-right", "right")]
FAN_AZIMUTH = torch.tensor([90.0, 45.0, 0.0, -45.0, -90.0], dtype=torch.float64).deg2rad()
# The thresholds, chosen on validation maps.
THRESHOLDS = dict(
    block=3.0,  # m: the way to the goal is open if the front ray is clear this far (or to the goal)
    clear=3.0,  # m: a deviation is open if its ray is clear this far
    margin=0.05,  # m: every move stops this short of what its ray sees
    notch=math.radians(15),  # the sweep's step
    max_turn=math.radians(135),  # the widest deviation from the goal's direction
    waste=5.0,  # m: go round while the detour has wasted less than this, then fly over;
    waste_wall=0.25,  # m: ... less than this if the obstacle looks like a wall:
    wall_span=3.0,  # m: three neighbouring horizontal rays end on one straight line this long
    wall_tol=0.05,  # m: (the middle end this near the line through the outer two)
    climb_step=0.05,  # m: climb in steps this small (the overshoot above an obstacle)
    level_step=0.1,  # m: fly level in steps this small (the overshoot before the descent)
    look_step=1e-5,  # m: a step that only turns the LiDAR
    align=math.radians(1.0),  # the LiDAR points where wanted within this
)
STARTED, COS, SIN, DEVIATION, WASTE, BUDGET, CLIMBING = range(7)  # the memory


def wrap(angle):
    """An angle in [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def along(angle, length, dz=None):
    """Displacements (B, 3): length metres in the horizontal direction angle, and dz up (default
    0)."""
    return torch.stack(
        [
            torch.cos(angle) * length,
            torch.sin(angle) * length,
            torch.zeros_like(length) if dz is None else dz,
        ],
        -1,
    )


class ScriptedController(nn.Module):
    """The rules of the module's docstring as a policy with no parameters: forward(obs, state) ->
    (action, None, state), obs (B, obs_dim) float32 as env.py makes it, state (B, state_size)."""

    state_size = 7

    def __init__(
        self,
        obs_scale,
        obs_layout,
        v_ground=1.0,
        v_air=2.0,
        dt=1.0,
        lidar_range=10.0,
        flight_z=0.2,
        **thresholds,
    ):
        super().__init__()
        if unknown := set(thresholds) - set(THRESHOLDS):
            raise ValueError(
                f"ScriptedController: unknown threshold(s) {sorted(unknown)} "
                f"(known: {', '.join(THRESHOLDS)})"
            )
        for name, value in {**THRESHOLDS, **thresholds}.items():
            setattr(self, name, value)
        self.scale = torch.as_tensor(
            obs_scale, dtype=torch.float64
        )  # the observation's parts in metres
        ends = torch.cumsum(torch.tensor([n for _, n in obs_layout]), 0).tolist()
        self.part = {
            name: slice(end - n, end) for (name, n), end in zip(obs_layout, ends, strict=True)
        }
        self.v_ground, self.v_air, self.dt, self.range, self.flight_z = (
            v_ground,
            v_air,
            dt,
            lidar_range,
            flight_z,
        )

    @classmethod
    def for_env(cls, env, **thresholds):
        """The controller for an env: its observation's scale and layout and its robot's constants
        (env.cfg)."""
        c = env.cfg
        return cls(
            env.obs_scale,
            env.obs_layout,
            c.v_ground,
            c.v_air,
            c.dt,
            c.lidar_range,
            c.flight_z,
            **thresholds,
        )

    def wall_like(self, ray):
        """True where three neighbouring horizontal rays end on one straight line at least wall_span
        long."""
        r = ray[:, FAN]
        azimuth = FAN_AZIMUTH.to(ray)
        ends = torch.stack(
            [r * torch.cos(azimuth), r * torch.sin(azimuth)], -1
        )  # (B, 5, 2), robot frame
        a, b, c = ends[:, :-2], ends[:, 1:-1], ends[:, 2:]  # the three triples
        span = torch.linalg.norm(c - a, dim=-1)
        off = (
            (c - a)[..., 0] * (b - a)[..., 1] - (c - a)[..., 1] * (b - a)[..., 0]
        ).abs() / span.clamp(min=1e-9)
        hit = r < self.range - 1e-6
        return (
            hit[:, :-2]
            & hit[:, 1:-1]
            & hit[:, 2:]
            & (span >= self.wall_span)
            & (off <= self.wall_tol)
        ).any(1)

    def forward(self, obs, state=None):
        state = obs.new_zeros(len(obs), self.state_size) if state is None else state
        x, mem = (
            obs[:, : len(self.scale)].double() * self.scale.to(obs.device),
            state.double(),
        )
        part = lambda name: x[:, self.part[name]]
        pos, step, goal, ray = (
            part("position"),
            part("velocity") * self.dt,
            part("goal")[:, :2],
            part("lidar"),
        )
        z, F, FD, m = pos[:, 2], ray[:, FRONT], ray[:, FRONT_DOWN], self.margin
        zero, full = torch.zeros_like(z), lambda v: torch.full_like(z, v)
        # The heading: the last horizontal step's direction (env.py's rule), else the remembered
        # one.
        to_goal, dist = (
            torch.atan2(goal[:, 1], goal[:, 0]),
            torch.linalg.norm(goal, dim=1),
        )
        heading = torch.where(mem[:, STARTED] > 0.5, torch.atan2(mem[:, SIN], mem[:, COS]), to_goal)
        step_len = torch.linalg.norm(step[:, :2], dim=1)
        heading = torch.where(step_len > 1e-9, torch.atan2(step[:, 1], step[:, 0]), heading)
        waste = mem[:, WASTE] + step_len - (step[:, :2] * goal).sum(1) / dist.clamp(min=1e-9)
        dev, climbing, air = (
            mem[:, DEVIATION],
            mem[:, CLIMBING] > 0.5,
            z > self.flight_z,
        )
        up = along(
            heading,
            zero,
            torch.where(
                z < self.flight_z - 2e-4,
                self.flight_z - 1e-4 - z,
                full(self.climb_step),
            ),
        )
        ahead = torch.minimum(F - m, full(self.v_ground * self.dt)).clamp(
            min=0
        )  # a ground step along the front ray
        # -- on the ground (rules 1-3) --------------------------------------------------------
        want = to_goal + dev
        look = wrap(want - heading).abs() > self.align  # rule 1
        straight = dev == 0
        open_ = F >= torch.where(straight, dist.clamp(max=self.block), full(self.clear)) + m
        drive = along(heading, torch.where(straight, torch.minimum(ahead, dist), ahead))  # rule 2
        back = torch.where(dev.abs() <= self.notch + 1e-9, zero, dev - torch.sign(dev) * self.notch)
        side = torch.where(
            straight,
            torch.where(ray[:, FRONT_LEFT] >= ray[:, FRONT_RIGHT], 1.0, -1.0),
            torch.sign(dev),
        )
        wider = dev + side * self.notch  # rule 3
        budget = torch.where(
            straight & ~look & ~climbing,
            torch.where(self.wall_like(ray), self.waste_wall, self.waste),
            mem[:, BUDGET],
        )  # set whenever the way to the goal is looked at
        give_up = (wider.abs() > self.max_turn + 1e-9) | (waste >= budget)
        wider = torch.where(give_up, zero, wider)
        blocked = torch.where(
            climbing[:, None],
            torch.where((F - m > 0.02)[:, None], along(heading, ahead), up),
            along(to_goal + wider, full(self.look_step)),
        )
        ground = torch.where(open_[:, None], drive, blocked)
        ground = torch.where(look[:, None], along(want, full(self.look_step)), ground)
        new_dev = torch.where(look | climbing, dev, torch.where(open_, back, wider))
        new_waste = torch.where(~look & open_ & straight, zero, waste)
        new_climbing = torch.where(look, climbing, ~open_ & (climbing | give_up))
        landing = ~air & (z > 1e-6) & ~climbing  # rule 6, the rest
        ground = torch.where(
            landing[:, None],
            along(heading, torch.where(F - m >= z, z, zero), -z),
            ground,
        )
        # -- in the air (rules 4-6) -----------------------------------------------------------
        down = torch.minimum(
            torch.minimum(full(self.v_air * self.dt / math.sqrt(2)), z - self.flight_z + 1e-4),
            F - m,
        )
        flight = torch.where(
            (F < m + self.level_step)[:, None],
            up,  # rule 4
            torch.where(
                (FD < self.range - 1e-6)[:, None],
                along(heading, full(self.level_step)),  # 5
                along(heading, down.clamp(min=0), -down.clamp(min=0)),
            ),
        )  # 6
        d = torch.where(air[:, None], flight, ground)
        reach = torch.where(air, self.v_air, self.v_ground) * self.dt  # v = action * speed
        d = d * (reach / torch.linalg.norm(d, dim=1).clamp(min=1e-12)).clamp(max=1.0)[:, None]
        keep = ~air & ~landing  # a flight starts afresh
        new = torch.stack(
            [
                torch.ones_like(z),
                torch.cos(heading),
                torch.sin(heading),
                torch.where(keep, new_dev, zero),
                torch.where(keep, new_waste, zero),
                torch.where(keep, budget, zero),
                (keep & new_climbing).double(),
            ],
            -1,
        )
        return (d / reach[:, None]).float(), None, new.to(state.dtype)


# The residual's reach (ResidualEnv): the policy's action, clipped to [-1, 1], turns the
# controller's horizontal move by up to TURN and stretches it, and its vertical move, by up to
# STRETCH of their lengths.
TURN, STRETCH = math.radians(15.0), 0.5


def corrected(base, a):
    """The controller's actions base (B, 3) corrected by the policy's a (B, 3), in the heading's
    frame: the horizontal part turned by TURN * a0 and scaled by 1 + STRETCH * a1, the vertical
    part scaled by 1 + STRETCH * a2 (a clipped to [-1, 1]). A zero a returns base bit for bit. The
    frame keeps the controller's own kinds of move: a look stays a look (a tiny horizontal step),
    a climb stays straight up (a horizontal part of a climb would turn the LiDAR), a drive on the
    floor stays on the floor (a lift would start the landing rule)."""
    a = np.clip(np.asarray(a, float), -1.0, 1.0)
    turn, grow = TURN * a[:, 0], 1.0 + STRETCH * a[:, 1]
    c, s = np.cos(turn), np.sin(turn)
    x, y = base[:, 0], base[:, 1]
    return np.stack(
        [
            (c * x - s * y) * grow,
            (s * x + c * y) * grow,
            base[:, 2] * (1.0 + STRETCH * a[:, 2]),
        ],
        1,
    )


class ResidualEnv:
    """An env whose actions correct the scripted controller's (residual RL, Silver et al. 2018;
    ippo.py train --guide residual): step(a) steps the wrapped env with corrected(controller's
    action, a), so a zero action drives as the controller does. A correction added to the action
    would not do: a look is a step of 1e-5 m that any addition outweighs, and a little sideways
    motion on a climb, or lift on the floor, breaks the controller's memory (measured: 0.6 % of
    each step, added, leaves every validation episode unfinished; in the heading's frame, noise of
    0.05 leaves them all successful). The policy sees the observation with the controller's action
    for it appended (obs_layout's last part, "guide"), so that it knows what it corrects. The
    controller's memory restarts where an episode ends (its zero state begins one). Everything else
    (num_envs, cfg, pool, ...) is the wrapped env's."""

    def __init__(self, env, controller=None):
        self.env, self.controller = env, controller or ScriptedController.for_env(env)
        self.obs_layout = tuple(env.obs_layout) + (("guide", 3),)
        self.obs_dim = env.obs_dim + 3
        self.obs_low = np.append(env.obs_low, -np.ones(3, np.float32))
        self.obs_high = np.append(env.obs_high, np.ones(3, np.float32))

    def __getattr__(self, name):
        if name == "env":  # (before __init__ has set it, e.g. while unpickling)
            raise AttributeError(name)
        return getattr(self.env, name)

    @torch.no_grad()
    def guided(self, obs, state):
        """obs with the controller's action from state appended, that action, the next state."""
        base, _, after = self.controller(torch.as_tensor(obs), state)
        return (
            np.hstack([obs, base.numpy().astype(obs.dtype)]),
            base.double().numpy(),
            after,
        )

    def reset(self, seed=None):
        obs, info = self.env.reset(seed=seed)
        state = torch.zeros(self.env.num_envs, self.controller.state_size)  # as evaluate keeps it
        obs, self.base, self.after = self.guided(obs, state)
        return obs, info

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(corrected(self.base, actions))
        state, done = self.after, info["done"]
        final = np.hstack([info["final_obs"], np.zeros((len(done), 3), np.float32)])
        if truncated.any():  # the observation a time limit bootstraps from, with its guide
            final[truncated] = self.guided(info["final_obs"][truncated], state[truncated])[0]
        state[torch.as_tensor(done)] = 0.0
        obs, self.base, self.after = self.guided(obs, state)
        return obs, reward, terminated, truncated, dict(info, final_obs=final)
