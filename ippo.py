"""ippo.py: the trainer of Jiang, Liu, Wang, Wang, "Global Path Planning for Land-Air
Amphibious Biomimetic Robot Based on Improved PPO" (Biomimetics 2026, 11(1), 25).

One PPO implementation with the paper's three improvements as flags (--gru: the Fig. 7
policy, §4.2; --ou: Ornstein-Uhlenbeck exploration, §4.3; --attn: the Fig. 10 value
network, §4.4), and DDPG, the §5.3 baseline, as a second short training function.
Read top to bottom: the configuration (Table 2) and the variants (Table 3); the networks;
the OU process; PPO (rollout, GAE, the update of Eq. 4-7); DDPG; evaluation and the run
record; the command line.

    python ippo.py train --variant IPPO --env 3 --seed 0 --out runs/ippo-env3-s0
    python ippo.py train --algo ppo --gru --ou --env 1 --episodes 500 --out runs/x
    python ippo.py eval --run runs/ippo-env3-s0 [--map-seed 7] [--episodes 25]
    python ippo.py bench                      # training env-steps per second, Env 3

The environment interface. The trainer needs only this, so any object that has it can
replace env.py's AmphibiousEnv (pass a factory to train(); see make_env):
    env.num_envs, env.obs_dim, env.act_dim              ints
    obs, info = env.reset(seed=None)                    obs float32 (N, obs_dim), scaled to about [-1, 1]
    obs, reward, terminated, truncated, info = env.step(actions)    actions (N, act_dim) in [-1, 1]
    info["done"]         (N,) bool, terminated | truncated; done envs are reset in the same call
    info["final_obs"]    (N, obs_dim) the last observation of a finished episode (bootstraps truncation)
    info["final"][key]   (N,) totals of the finished episodes: return, steps, path_length,
                         flight_length, ground_length, energy_J, mode_switches, smoothness,
                         success, collision, truncated; and "position" (N, 3)
    info["position"]     (N, 3) positions after reset and after each step (the evaluation's paths)
"""
import argparse
import copy
import csv
import itertools
import json
import math
import os
import platform
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
from tqdm import tqdm

HERE = Path(__file__).resolve().parent
LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0   # the clamp of the policy's log std (--log-std-min raises the floor)


# --------------------------------------------------------------------------------------
# Table 2 (§5.1) and Table 3 (§5.2): every hyper-parameter, and the ablation variants.
# paper= names where the paper gives the value; None marks our own choice.
# --------------------------------------------------------------------------------------
def hp(default, help, paper=None, choices=None):
    """A hyper-parameter: its default, a one-line help (shown by --help), its source in
    the paper (None: not from the paper, our choice) and, optionally, its allowed values."""
    return field(default=default, metadata=dict(help=help, paper=paper, choices=choices, table2=True))


def run_arg(default, help, choices=None):
    """A choice of run (what to train, where, on which machine), not a Table 2 row."""
    return field(default=default, metadata=dict(help=help, paper=None, choices=choices, table2=False))


@dataclass
class Config:
    """Every hyper-parameter (the generated Table 2) and every choice of run; each field
    is a flag of `ippo.py train` (underscores become dashes)."""
    # -- what to train ----------------------------------------------------------------
    algo: str = run_arg("ppo", "algorithm: ppo (PPO with the flags below) or ddpg (the §5.3 baseline)",
                        choices=("ppo", "ddpg"))
    gru: bool = run_arg(False, "policy with a GRU (Fig. 7, §4.2), trained as recurrent PPO")
    ou: bool = run_arg(False, "Ornstein-Uhlenbeck exploration noise (§4.3, Eq. 25-26); DDPG always uses it")
    attn: bool = run_arg(False, "value network with multi-head self-attention (Fig. 10, §4.4)")
    variant: str = run_arg("", "Table 3 shorthand that sets algo, gru, ou and attn (recorded for every run)",
                           choices=("", "PPO", "PPO_ATTEN", "PPO_OU", "PPO_GRU", "IPPO", "DDPG", "custom"))
    env: int = run_arg(3, "environment: map 1, 2 or 3 of Fig. 11", choices=(1, 2, 3))
    wall_heights: str = run_arg("", "cross-map wall heights in m, comma-separated (default: the map's own)")
    seed: int = run_arg(0, "one seed for torch, numpy, the env, the OU noise and replay sampling")
    # -- budget: whichever of episodes, steps and seconds ends first ------------------
    episodes: int = hp(4100, "training episodes (Table 2 'training rounds')", paper="Table 2")
    steps: int = run_arg(50_000_000, "env-step cap (a large cap: the paper budgets episodes only)")
    seconds: float = run_arg(0.0, "wall-clock cap in seconds, 0 = none (bench uses it)")
    # -- environment (env.py's defaults are the paper's) -------------------------------
    max_steps: int = hp(800, "maximum steps per episode, then truncation (bootstrapped)", paper="Table 2")
    # The learning study's levers (README, "Deviations from the paper"); the paper's
    # setting is --explore-starts 0 --alt-near-wall 1 --sigma-over 0.5.
    explore_starts: float = run_arg(0.75, "share of training episodes with an exploring start (evaluation: never; "
                                    "learning study section 13: 0.75, not 0.5)")
    explore_anywhere: float = run_arg(0.0, "share of the exploring starts anywhere on the map (else before a wall)")
    explore_air: float = run_arg(0.5, "share of the wall-front exploring starts in the air, above the wall")
    train_jitter: float = run_arg(1.5, "training start and goal jitter on the ground, m (the evaluation's; 0: fixed)")
    wall_curriculum: int = run_arg(0, "training walls rise from --curriculum-start to the map's heights over this "
                                   "many env steps (0: off; evaluation always has the full walls)")
    curriculum_start: float = run_arg(1.0, "the curriculum's first wall height, m (lower walls keep their own)")
    goal_scale: float = run_arg(0.0, "observed goal offset and distance in units of this many m (0: the map size, the fixed scaling)")
    goal_local: float = run_arg(5.0, "also observe the goal offset clipped to +-M m, in units of M (2 more inputs; "
                                "0: off, the paper's 21-number state; learning study section 10)")
    goal_local_z: bool = run_arg(False, "observe the --goal-local offset's z part too (3 inputs, not 2; learning "
                                 "study sections 11-12: more runs never cross the first wall with it)")
    alt_near_wall: float = run_arg(0.0, "factor on the altitude penalty (Eq. 11) while L_obstacle = 1 (paper: 1)")
    traversal: str = run_arg("potential", "Eq. 15 term: potential-based (default) or the paper's literal one",
                        choices=("potential", "literal"))
    sigma_over: float = run_arg(2.0, "Eq. 15 width sigma of the traversal bell, m^2 (paper: 0.5; the learning "
                                "study's section 9: a wider bell pays for the first metres of a climb)")
    env_kwargs: str = run_arg("", "further env overrides as JSON, e.g. '{\"freeze_s\": 0}'")
    # -- PPO (§3, Eq. 4-7) ---------------------------------------------------------------
    gamma: float = hp(0.995, "discount factor (also the env's shaping discount)", paper="Table 2")
    gae_lambda: float = hp(0.95, "GAE factor lambda", paper="Table 2")
    lr: float = hp(2.5e-4, "Adam learning rate (PPO; DDPG actor and critic)", paper="Table 2")
    clip_eps: float = hp(0.2, "clipping range epsilon of Eq. 5", paper="Table 2")
    minibatch: int = hp(256, "minibatch size in transitions (PPO and DDPG)", paper="Table 2 'batch size'")
    num_envs: int = hp(16, "parallel environments")
    rollout: int = hp(128, "rollout steps per env between PPO updates (16 x 128 = 2048 transitions)")
    epochs: int = hp(4, "PPO epochs over each rollout")
    vf_coef: float = hp(0.5, "c1 of Eq. 7, weight of the value loss")
    ent_coef: float = hp(0.001, "c2 of Eq. 7, weight of the entropy bonus")
    max_grad_norm: float = hp(0.5, "global gradient-norm clip")
    norm_adv: bool = hp(True, "normalise advantages per minibatch")
    anneal_lr: bool = hp(False, "anneal the learning rate linearly to 0 over the budget, whichever of episodes, "
                         "steps and seconds ends first (default: constant)")
    reward_scale: float = hp(0.01, "fixed factor on rewards for critics and advantages (no running statistics)")
    # -- networks (Fig. 7 and Fig. 10) -------------------------------------------------
    hidden: int = hp(128, "width of the feature layer and of the GRU (MLP critics: 2 layers)", paper="Fig. 7")
    head: int = hp(64, "width of the mean and std heads", paper="Fig. 7")
    std_head: bool = hp(True, "state-dependent std head (Fig. 7), else a state-independent log std", paper="Fig. 7")
    log_std_init: float = hp(-1.0, "initial log std of the Gaussian policy (std 0.37; the learning study's "
                             "section 9: -0.5 often fails on Env 3)")
    log_std_min: float = hp(LOG_STD_MIN, "lower clamp of the policy's log std (a floor on its exploration)")
    chunk: int = hp(16, "GRU: sequence length replayed in the update (divides rollout)")
    attn_heads: int = hp(2, "attention heads h of Eq. 27-30")
    attn_dim: int = hp(32, "token embedding width D (each head uses D / h)")
    attn_tokens: str = hp("groups", "tokens: groups (position, velocity, goal, 11 rays: 14) or scalars (21)",
                          choices=("groups", "scalars"))
    # -- OU process (§4.3, Eq. 25-26) --------------------------------------------------
    ou_theta: float = hp(0.5, "PPO: OU mean-reversion rate theta (lag-1 autocorrelation 1 - theta dt; the "
                         "learning study's choice: 0.15 fails on Env 3)")
    ou_sigma: float = hp(0.2, "OU volatility sigma (PPO rescales to unit variance, so only DDPG feels it)")
    ou_dt: float = hp(1.0, "OU time step (one env step)")
    ou_likelihood: str = hp("recomputed", "PPO likelihood under OU noise: the law of a_t given the previous "
                            "step, with n_{t-1} recomputed from a_{t-1} by the networks being updated (the exact "
                            "gradient); stored: n_{t-1} as drawn while acting (biased; runs before it existed); "
                            "marginal: N(mean, std), as if the draws were independent (biased)",
                            choices=("recomputed", "stored", "marginal"))
    # -- DDPG (§5.3) -------------------------------------------------------------------
    ddpg_hidden: int = hp(128, "DDPG: width of the two hidden layers of actor and critic (as the PPO networks)")
    buffer_size: int = hp(1_000_000, "DDPG: replay buffer capacity in transitions")
    tau: float = hp(0.005, "DDPG: soft target update rate")
    twin_q: bool = run_arg(False, "DDPG: a second critic, and the smaller target value of the two in the Bellman "
                           "target (TD3's clipped double Q, not the paper's DDPG; learning study section 14)")
    ddpg_ou_theta: float = hp(0.15, "DDPG: theta of its additive OU noise (the original DDPG value)")
    learning_starts: int = hp(10_000, "DDPG: env steps of uniform random actions before learning")
    updates_per_step: int = hp(2, "DDPG: gradient steps per vector step (num_envs transitions; the learning "
                               "study's section 8: 4 learns no better and takes 45 % longer)")
    # -- evaluation (25 deterministic episodes from the fixed start) and the machine ----
    eval_episodes: int = hp(25, "evaluation episodes (the paper's 25 independent runs)", paper="§5.3")
    eval_seed: int = hp(2026, "evaluation seed, the same for every algorithm and training seed")
    eval_jitter: float = hp(1.5, "evaluation start and goal jitter on the ground, m")
    eval_every: int = run_arg(0, "also evaluate every this many env steps during training (evals.csv), 0 = never")
    unseen_maps: int = run_arg(0, "after training, also evaluate on unseen maps 1..K of the generator (unseen.json)")
    threads: int = run_arg(1, "torch threads (1: parallel runs do not oversubscribe cores)")
    device: str = run_arg("cpu", "torch device", choices=("cpu", "cuda"))
    progress: bool = run_arg(True, "show a tqdm bar")


# The range of every numeric field, checked by check_config and stated by --help: ">= 1" a
# bound, "(0, 1]" an interval (round brackets leave the end out). Floats must be finite.
VALID = dict(
    seed=">= 0", episodes=">= 1", steps=">= 1", seconds=">= 0", max_steps=">= 1", explore_starts="[0, 1]",
    explore_anywhere="[0, 1]", explore_air="[0, 1]", train_jitter=">= 0", wall_curriculum=">= 0",
    curriculum_start="> 0", goal_scale=">= 0", goal_local=">= 0", alt_near_wall=">= 0", sigma_over="> 0",
    gamma="(0, 1]", gae_lambda="[0, 1]", lr="> 0", clip_eps="(0, 1)", minibatch=">= 1", num_envs=">= 1",
    rollout=">= 1", epochs=">= 1", vf_coef=">= 0", ent_coef=">= 0", max_grad_norm="> 0", reward_scale="> 0",
    hidden=">= 1", head=">= 1", log_std_init=f"[{LOG_STD_MIN:g}, {LOG_STD_MAX:g}]",
    log_std_min=f"< {LOG_STD_MAX:g}", chunk=">= 1", attn_heads=">= 1", attn_dim=">= 1", ou_theta="> 0",
    ou_sigma="> 0", ou_dt="> 0", ddpg_hidden=">= 1", buffer_size=">= 1", tau="(0, 1]", ddpg_ou_theta="> 0",
    learning_starts=">= 0", updates_per_step=">= 1", eval_episodes=">= 1", eval_seed=">= 0", eval_jitter=">= 0",
    eval_every=">= 0", unseen_maps=">= 0", threads=">= 1")


def in_range(v, rule):
    """Whether the number v satisfies a VALID rule (NaN satisfies none)."""
    if rule[0] in "([":
        lo, hi = (float(x) for x in rule[1:-1].split(","))
        return (lo < v if rule[0] == "(" else lo <= v) and (v < hi if rule[-1] == ")" else v <= hi)
    op, bound = rule.split()
    return {">": v > float(bound), ">=": v >= float(bound), "<": v < float(bound)}[op]


def table2_rows():
    """(name, default, source in the paper or None, help) of every hyper-parameter: the
    generated Table 2 with its "from the paper?" column (the env's reward coefficients
    are in env.py's EnvConfig)."""
    return [(f.name, f.default, f.metadata["paper"], f.metadata["help"])
            for f in fields(Config) if f.metadata["table2"]]


VARIANTS = {  # Table 3 (and the §5.3 baseline)
    "PPO": dict(algo="ppo", gru=False, ou=False, attn=False),
    "PPO_ATTEN": dict(algo="ppo", gru=False, ou=False, attn=True),
    "PPO_OU": dict(algo="ppo", gru=False, ou=True, attn=False),
    "PPO_GRU": dict(algo="ppo", gru=True, ou=False, attn=False),
    "IPPO": dict(algo="ppo", gru=True, ou=True, attn=True),
    "DDPG": dict(algo="ddpg", gru=False, ou=True, attn=False),
}


def variant_name(cfg):
    """The Table 3 name of a configuration's flags, or "custom"."""
    flags = dict(algo=cfg.algo, gru=cfg.gru, ou=cfg.ou or cfg.algo == "ddpg", attn=cfg.attn)
    return next((k for k, v in VARIANTS.items() if v == flags), "custom")


def fail(msg):
    """Stop with a one-line error (the command line's way to report bad input)."""
    raise SystemExit(f"ippo.py: error: {msg}")


def flag(name):
    return "--" + name.replace("_", "-")


def check_config(cfg):
    """Reject settings that cannot work, with a one-line message that names the flag: each
    field's type, its choices or its VALID range, then the rules that tie fields together."""
    for f in fields(Config):
        v, ch = getattr(cfg, f.name), f.metadata["choices"]
        if ch and v not in ch:
            fail(f"{flag(f.name)} must be one of {[c for c in ch if c not in ('', 'custom')]}, got {v!r}")
        if type(f.default) in (bool, str) or ch:
            if type(v) is not type(f.default):
                fail(f"{flag(f.name)} must be a {type(f.default).__name__}, got {v!r}")
            continue
        number = (int,) if type(f.default) is int else (int, float)
        if isinstance(v, bool) or not isinstance(v, number) or (isinstance(v, float) and not math.isfinite(v)):
            fail(f"{flag(f.name)} must be a finite {type(f.default).__name__}, got {v!r}")
        if not in_range(v, VALID[f.name]):
            rule = VALID[f.name]
            fail(f"{flag(f.name)} must be {'in ' * (rule[0] in '([')}{rule}, got {v!r}")
    if not (cfg.ou_theta * cfg.ou_dt < 2 and cfg.ddpg_ou_theta * cfg.ou_dt < 2):
        fail(f"the OU process needs theta dt < 2 (--ou-theta, --ddpg-ou-theta, --ou-dt), got theta {cfg.ou_theta}, "
             f"{cfg.ddpg_ou_theta} and dt {cfg.ou_dt}")
    if not cfg.log_std_min <= cfg.log_std_init:
        fail(f"--log-std-init ({cfg.log_std_init}) must not be below --log-std-min ({cfg.log_std_min})")
    if cfg.wall_curriculum > cfg.steps:
        fail(f"--wall-curriculum ({cfg.wall_curriculum}) must end within the budget of --steps ({cfg.steps}): "
             "else training ends on lower walls than the evaluation's")
    try:
        heights = wall_heights(cfg)
    except ValueError:
        fail(f"--wall-heights must be heights in m separated by commas, e.g. 1.5,2, got {cfg.wall_heights!r}")
    from env import MAP_SIZE, PAPER_MAPS
    n_walls, ceiling = len(PAPER_MAPS[cfg.env]["wall_heights"]), MAP_SIZE[2]
    if heights is not None and (len(heights) != n_walls or not all(0 < h < ceiling for h in heights)):
        fail(f"--wall-heights must give env {cfg.env}'s {n_walls} cross-map wall(s) a height in (0, {ceiling:g}) m each, "
             f"got {cfg.wall_heights!r}")
    if cfg.goal_local_z and not cfg.goal_local:
        fail("--goal-local-z observes the z part of the --goal-local offset: it needs --goal-local > 0")
    if cfg.twin_q and cfg.algo != "ddpg":
        fail("--twin-q is a DDPG flag (PPO's critic is a value function V(s))")
    if cfg.algo == "ddpg" and (cfg.gru or cfg.attn):
        fail("--gru and --attn are PPO flags (DDPG has a feed-forward actor and Q critic)")
    if cfg.gru and cfg.rollout % cfg.chunk:
        fail(f"--rollout ({cfg.rollout}) must be a multiple of --chunk ({cfg.chunk}) with --gru")
    if cfg.attn_dim % cfg.attn_heads:
        fail(f"--attn-dim ({cfg.attn_dim}) must be a multiple of --attn-heads ({cfg.attn_heads})")
    if cfg.device == "cuda" and not torch.cuda.is_available():
        fail("--device cuda: no CUDA device here")
    try:
        kw = json.loads(cfg.env_kwargs or "{}")
        assert isinstance(kw, dict)
    except (ValueError, AssertionError):
        fail(f"--env-kwargs must be a JSON object, got {cfg.env_kwargs!r}")


def make_env(cfg, num_envs, seed, evaluation=False, map_seed=None):
    """The default env factory: env.py's AmphibiousEnv on map cfg.env (or an unseen map of
    the same generator). Training envs get the exploring starts, evaluation envs the
    evaluation's start and goal jitter. Any factory with this signature can replace it."""
    from env import AmphibiousEnv, make_map
    kw = dict(gamma=cfg.gamma, traversal=cfg.traversal, max_steps=cfg.max_steps, alt_near_wall=cfg.alt_near_wall,
              goal_scale=cfg.goal_scale, sigma_over=cfg.sigma_over, goal_local=cfg.goal_local,
              goal_local_z=cfg.goal_local_z)
    if not evaluation:
        kw.update(explore_starts=cfg.explore_starts, explore_anywhere=cfg.explore_anywhere, explore_air=cfg.explore_air,
                  start_jitter=cfg.train_jitter, goal_jitter=cfg.train_jitter)
    kw.update(json.loads(cfg.env_kwargs or "{}"))
    if evaluation:   # the evaluation's protocol: the fixed start with jitter, whatever env_kwargs says
        kw.update(start_jitter=cfg.eval_jitter, goal_jitter=cfg.eval_jitter, explore_starts=0.0)
    try:
        where = make_map(cfg.env, seed=map_seed, wall_heights=wall_heights(cfg))
        return AmphibiousEnv(env_id=where, num_envs=num_envs, seed=seed, **kw)
    except (ValueError, RuntimeError) as e:   # e.g. an unknown env option in env_kwargs, or bad heights
        fail(str(e))


def wall_heights(cfg):
    """The cross-map wall heights of --wall-heights as floats, or None for the map's own."""
    return [float(h) for h in cfg.wall_heights.split(",")] if cfg.wall_heights else None


class WallCurriculum:
    """Training walls that grow to the map's heights (the learning study's section 7):
    each cross-map wall starts at min(curriculum_start, its height) and rises linearly,
    in 0.1 m stages, to its full height after cfg.wall_curriculum env steps. Called
    between updates with the env steps so far; evaluation envs always have full walls."""

    def __init__(self, cfg, envs):
        self.cfg, self.envs, self.stage = cfg, envs, None
        if cfg.wall_curriculum:
            if not (hasattr(envs, "set_map") and hasattr(envs, "map")):
                fail("--wall-curriculum needs envs with a map and set_map(map), as env.py's AmphibiousEnv has")
            self.map = envs.map                                # the full walls, whatever map envs train on
            self.full = self.map.wall_height.copy()
            self.low = np.minimum(cfg.curriculum_start, self.full)

    def heights(self, env_steps):
        frac = min(1.0, env_steps / self.cfg.wall_curriculum)
        if frac >= 1.0:
            return tuple(self.full)
        staged = np.floor(10 * (self.low + frac * (self.full - self.low)) + 1e-9) / 10
        return tuple(np.maximum(self.low, staged))

    def __call__(self, env_steps):
        if not self.cfg.wall_curriculum:
            return
        h = self.heights(env_steps)
        if h != self.stage:
            self.stage = h
            self.envs.set_map(self.map.with_wall_heights(h))


# --------------------------------------------------------------------------------------
# §3 and §4.2, §4.4: the networks. Actor: the Fig. 7 policy (or its feed-forward twin);
# critic: an MLP, or the Fig. 10 value network with multi-head self-attention.
# --------------------------------------------------------------------------------------

def layer_init(layer, std=math.sqrt(2), bias=0.0):
    """Orthogonal weights and constant bias (the PPO implementation detail; not from the paper)."""
    nn.init.orthogonal_(layer.weight, std)
    if layer.bias is not None:
        nn.init.constant_(layer.bias, bias)
    return layer


class GRUCell(nn.Module):
    """The GRU of Fig. 6, written as Eq. 21-24 (the original GRU, with the reset gate
    applied to h before the candidate's weights; torch.nn.GRUCell applies it after).
    [h, x] @ W is split into x @ W_x + h @ W_h so that the x parts of a whole sequence
    are computed in one matrix product (x_part) before the time loop."""

    def __init__(self, n_in, n_h):
        super().__init__()
        self.x_part = layer_init(nn.Linear(n_in, 3 * n_h), 1.0)          # W_r, W_z, W_h~ on x_t; b_r, b_z, b_h
        self.h_rz = layer_init(nn.Linear(n_h, 2 * n_h, bias=False), 1.0)  # W_r, W_z on h_{t-1}
        self.h_cand = layer_init(nn.Linear(n_h, n_h, bias=False), 1.0)    # W_h~ on r_t * h_{t-1}

    def forward(self, xw, h):
        """One step from xw = x_part(x_t) and h = h_{t-1}; returns h_t."""
        xr, xz, xh = xw.chunk(3, -1)
        hr, hz = self.h_rz(h).chunk(2, -1)
        r = torch.sigmoid(xr + hr)                        # Eq. 21
        z = torch.sigmoid(xz + hz)                        # Eq. 22
        h_cand = torch.tanh(xh + self.h_cand(r * h))      # Eq. 23
        return z * h_cand + (1 - z) * h                   # Eq. 24


class Actor(nn.Module):
    """The Gaussian policy. With gru (Fig. 7): FC 128 + ReLU -> GRU 128 -> two heads of
    64 (FC 64 + ReLU + FC act_dim) for the mean and the log std. Without gru: the same
    with the GRU replaced by FC 128 + ReLU, so the ablation changes only the memory.
    std = exp(clamped log std); with std_head=False a state-independent parameter."""

    def __init__(self, obs_dim, act_dim, cfg):
        super().__init__()
        H, F = cfg.hidden, cfg.head
        self.gru, self.std_from_head, self.hidden, self.log_std_min = cfg.gru, cfg.std_head, H, cfg.log_std_min
        self.features = nn.Sequential(layer_init(nn.Linear(obs_dim, H)), nn.ReLU())
        if self.gru:
            self.cell = GRUCell(H, H)
        else:
            self.mid = nn.Sequential(layer_init(nn.Linear(H, H)), nn.ReLU())
        self.mean_head = nn.Sequential(layer_init(nn.Linear(H, F)), nn.ReLU(),
                                       layer_init(nn.Linear(F, act_dim), 0.01))
        if self.std_from_head:
            self.std_head = nn.Sequential(layer_init(nn.Linear(H, F)), nn.ReLU(),
                                          layer_init(nn.Linear(F, act_dim), 0.01, cfg.log_std_init))
        else:
            self.log_std = nn.Parameter(torch.full((act_dim,), cfg.log_std_init))

    def heads(self, y):
        mean = self.mean_head(y)
        log_std = self.std_head(y) if self.std_from_head else self.log_std.expand_as(mean)
        return mean, log_std.clamp(self.log_std_min, LOG_STD_MAX).exp()

    def forward(self, obs, h=None):
        """One time step: obs (B, obs_dim), h (B, hidden) -> mean, std (B, act_dim), new h."""
        y = self.features(obs)
        if self.gru:
            h = self.cell(self.cell.x_part(y), h)
            y = h
        else:
            y = self.mid(y)
        return (*self.heads(y), h)

    def forward_sequence(self, obs, h0, starts):
        """Replay stored sequences (time-major): obs (L, B, obs_dim), h0 (B, hidden) the
        hidden state stored at each sequence's first step, starts (L, B) 1.0 where an
        episode begins (the hidden state is zeroed there, as while acting)."""
        xw = self.cell.x_part(self.features(obs))         # all steps at once
        keep = (1.0 - starts).unsqueeze(-1)
        h, out = h0, []
        for t in range(obs.shape[0]):
            h = self.cell(xw[t], h * keep[t])
            out.append(h)
        return self.heads(torch.stack(out))


def token_groups(obs_dim, kind):
    """Which observation entries form each attention token. "groups" for env.py's 21-number
    state: position (x, y, z), velocity, goal (dx, dy, dz, D), then each LiDAR ray alone:
    14 tokens (with --goal-local a 15th, its 3 numbers, or 2 without z). "scalars" (and any
    other obs_dim): one token per number."""
    if kind == "groups" and obs_dim in (21, 23, 24):
        groups = [[0, 1, 2], [3, 4, 5], [6, 7, 8, 9]] + [[10 + i] for i in range(11)]
        if obs_dim > 21:
            groups.append(list(range(21, obs_dim)))   # the clipped goal offset
        return groups
    return [[i] for i in range(obs_dim)]


class Critic(nn.Module):
    """V(s). MLP: FC hidden + ReLU, FC hidden + ReLU, FC 1. With attn (Fig. 10): each
    token's features through its own linear map + ReLU (the MLP embedding), multi-head
    self-attention written out as Eq. 27-30 with a residual connection (not in the
    paper), then FC head + ReLU on the concatenated tokens and FC 1. Nothing mixes samples, so a batch gives the
    same values as one sample at a time."""

    def __init__(self, obs_dim, cfg, act_dim=0, width=None):
        super().__init__()
        H = width or cfg.hidden
        self.attn = cfg.attn and act_dim == 0
        if not self.attn:   # act_dim > 0: DDPG's Q(s, a) on the concatenation [s, a]
            self.net = nn.Sequential(layer_init(nn.Linear(obs_dim + act_dim, H)), nn.ReLU(),
                                     layer_init(nn.Linear(H, H)), nn.ReLU(), layer_init(nn.Linear(H, 1), 1.0))
            return
        groups = token_groups(obs_dim, cfg.attn_tokens)
        self.n_tok, D = len(groups), cfg.attn_dim
        self.h, self.dk = cfg.attn_heads, D // cfg.attn_heads
        mask = torch.zeros(obs_dim, self.n_tok * D)       # token i sees only its own features
        for i, g in enumerate(groups):
            mask[g, i * D:(i + 1) * D] = 1.0
        self.register_buffer("mask", mask)
        self.embed = nn.Linear(obs_dim, self.n_tok * D)   # all tokens' own linear maps side by side
        nn.init.zeros_(self.embed.bias)
        with torch.no_grad():
            self.embed.weight.zero_()
            for i, g in enumerate(groups):   # each token's block: orthogonal, gain sqrt(2)
                self.embed.weight[i * D:(i + 1) * D, g] = nn.init.orthogonal_(torch.empty(D, len(g)), math.sqrt(2))
        self.w_qkv = nn.Linear(D, 3 * D, bias=False)    # W_i^Q, W_i^K, W_i^V of all heads side by side
        self.w_o = nn.Linear(D, D, bias=False)
        F = cfg.head
        self.out = nn.Sequential(layer_init(nn.Linear(self.n_tok * D, F)), nn.ReLU(), layer_init(nn.Linear(F, 1), 1.0))

    def self_attention(self, X):
        """Multi-head self-attention over tokens X (B, N, D)."""
        B, N, _ = X.shape
        Q, K, V = (self.w_qkv(X).view(B, N, 3, self.h, self.dk).permute(2, 0, 3, 1, 4))   # Eq. 27, each (B, h, N, dk)
        A = torch.softmax(Q @ K.transpose(-2, -1) / math.sqrt(self.dk), -1)               # Eq. 28
        heads = A @ V                                                                     # Eq. 29
        return self.w_o(heads.transpose(1, 2).reshape(B, N, self.h * self.dk))            # Eq. 30

    def forward(self, obs, act=None):
        if not self.attn:
            x = obs if act is None else torch.cat([obs, act], -1)
            return self.net(x).squeeze(-1)
        W = self.embed.weight * self.mask.T                # block structure: one linear map per token
        X = torch.relu(nn.functional.linear(obs, W, self.embed.bias)).view(-1, self.n_tok, W.shape[0] // self.n_tok)
        X = X + self.self_attention(X)
        return self.out(X.flatten(1)).squeeze(-1)


# --------------------------------------------------------------------------------------
# §4.3: Ornstein-Uhlenbeck exploration (Eq. 25-26), one process per env and action
# dimension, reset at episode starts from the stationary law.
# --------------------------------------------------------------------------------------
def ou_step(x, eps, theta, sigma, dt, mu=0.0):
    """One step of the discretised OU process, eps ~ N(0, 1)."""
    return x + theta * (mu - x) * dt + sigma * math.sqrt(dt) * eps   # Eq. 26


def ou_stationary_std(theta, sigma, dt):
    """Eq. 26 is an AR(1) process with coefficient 1 - theta dt; its stationary std is
    sigma sqrt(dt / (1 - (1 - theta dt)^2))."""
    return sigma * math.sqrt(dt / (1.0 - (1.0 - theta * dt) ** 2))


class OUNoise:
    """OU noise of shape (num_envs, act_dim). unit=True divides by the stationary std
    (PPO's draw n_t, which replaces the N(0, 1) draw of a = mean + std n); unit=False gives
    the raw process (DDPG's additive noise)."""

    def __init__(self, shape, cfg, rng, unit=True):
        self.cfg, self.rng, self.shape = cfg, rng, shape
        self.std = ou_stationary_std(cfg.ou_theta, cfg.ou_sigma, cfg.ou_dt)
        self.scale = 1.0 / self.std if unit else 1.0
        self.x = rng.standard_normal(shape) * self.std     # x_0 from the stationary law

    def __call__(self):
        """The current noise; then advance every process by one step."""
        n = self.x * self.scale
        c = self.cfg
        self.x = ou_step(self.x, self.rng.standard_normal(self.shape), c.ou_theta, c.ou_sigma, c.ou_dt)
        return n

    def reset(self, done):
        """Restart the processes of envs whose episode ended."""
        k = int(done.sum())
        if k:
            self.x[done] = self.rng.standard_normal((k, self.shape[1])) * self.std


# --------------------------------------------------------------------------------------
# §3: PPO (Eq. 4-7) with generalised advantage estimation. One implementation for all
# five variants; the flags only change the actor, the critic and the noise.
# --------------------------------------------------------------------------------------
def ou_conditional(mean, std, n_prev, start, rho):
    """The law of a_t = mean + std n_t when n_t is the unit OU process: given the previous
    draw, n_t ~ N(rho n_{t-1}, 1 - rho^2) with rho = 1 - theta dt, so a_t ~ N(mean + std rho
    n_{t-1}, std sqrt(1 - rho^2)); at an episode start n_t is fresh, N(0, 1).
    In the update n_{t-1} must be a function of the parameters too: n_{t-1} = (a_{t-1} -
    mean(s_{t-1})) / std(s_{t-1}) with the networks being updated (PPOAgent.evaluate_actions,
    likelihood "recomputed"). Holding the draw stored at acting time fixed ("stored") drops
    that dependence and biases the policy gradient, as the marginal N(mean, std) does."""
    fresh = start.unsqueeze(-1) if torch.is_tensor(start) else start[..., None]
    return (mean + (1 - fresh) * std * rho * n_prev,
            std * (fresh + (1 - fresh) * math.sqrt(1 - rho * rho)))


def gaussian_logp(a, mean, std):
    """log N(a; mean, std), summed over action dimensions."""
    return (-0.5 * ((a - mean) / std) ** 2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)


def gaussian_entropy(std):
    """Entropy S of the diagonal Gaussian (Eq. 7)."""
    return (std.log() + 0.5 + 0.5 * math.log(2 * math.pi)).sum(-1)


def gae(rewards, values, terminated, truncated, final_values, last_value, gamma, lam):
    """Generalised advantage estimation (the A_t of Eq. 5) over a rollout shaped (T, N).
    values[t] = V(s_t); last_value = V(s_T) after the rollout. After a terminated step
    the future is worth 0; after a truncated one (time limit, not terminal) it is worth
    final_values[t] = V(final observation). Either way the advantage sum stops there,
    because the next row belongs to a new episode. Returns (advantages, value targets)."""
    T = len(rewards)
    adv = np.zeros_like(rewards)
    running = np.zeros_like(last_value)
    for t in reversed(range(T)):
        next_value = values[t + 1] if t + 1 < T else last_value
        next_value = np.where(truncated[t], final_values[t], next_value)
        next_value = np.where(terminated[t], 0.0, next_value)
        delta = rewards[t] + gamma * next_value - values[t]
        running = delta + gamma * lam * (1.0 - (terminated[t] | truncated[t])) * running
        adv[t] = running
    return adv, adv + values   # V_target of Eq. 6


def ppo_loss(logp, old_logp, adv, value, v_target, entropy, clip_eps, c1, c2):
    """The loss of Eq. 7 to minimise, with its parts."""
    ratio = (logp - old_logp).exp()                                            # Eq. 4
    l_clip = torch.min(ratio * adv, ratio.clamp(1 - clip_eps, 1 + clip_eps) * adv).mean()  # Eq. 5
    l_value = ((value - v_target) ** 2).mean()                                 # Eq. 6
    s = entropy.mean()
    loss = -l_clip + c1 * l_value - c2 * s                                     # Eq. 7
    return loss, dict(l_clip=l_clip.item(), l_value=l_value.item(), entropy=s.item(),
                      approx_kl=((ratio - 1) - ratio.log()).mean().item(),
                      clip_frac=((ratio - 1).abs() > clip_eps).float().mean().item())


class PPOAgent:
    """Actor, critic, optimiser and the state carried from one rollout to the next
    (the last observation, the GRU hidden state, the episode-start flags, the OU noise)."""

    def __init__(self, cfg, envs, rng, device, env_seed=None):
        self.cfg, self.envs, self.rng, self.device = cfg, envs, rng, device
        N, A = envs.num_envs, envs.act_dim
        self.actor = Actor(envs.obs_dim, A, cfg).to(device)
        self.critic = Critic(envs.obs_dim, cfg).to(device)
        self.params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.opt = torch.optim.Adam(self.params, lr=cfg.lr, eps=1e-5, fused=cfg.device == "cpu")
        self.noise = OUNoise((N, A), cfg, rng) if cfg.ou else None
        self.obs, _ = envs.reset(seed=env_seed)
        self.h = torch.zeros(N, cfg.hidden, device=device)
        self.start = np.ones(N, np.float32)   # 1.0: this step begins an episode
        self.n_prev = np.zeros((N, A))        # the previous step's noise draw n_{t-1}
        # the previous step's observation, action and GRU input state (the recomputed n_{t-1})
        self.prev = dict(obs=np.zeros_like(self.obs), act=np.zeros((N, A), np.float32),
                         hidden=np.zeros((N, cfg.hidden), np.float32))
        self.likelihood = cfg.ou_likelihood if cfg.ou else "iid"   # i.i.d. noise: N(mean, std) is exact
        self.rho = 1.0 - cfg.ou_theta * cfg.ou_dt

    def draw(self):
        """n_t: the OU sample scaled to unit variance, else i.i.d. N(0, 1)."""
        if self.noise is not None:
            return self.noise()
        return self.rng.standard_normal((self.envs.num_envs, self.envs.act_dim))

    @torch.no_grad()
    def rollout(self, log):
        """Act cfg.rollout steps in every env; returns the rollout as (T, N, ...) tensors,
        or None if the budget ended during it. The critic is not needed while acting, so
        V(s_t), V(final_obs) of truncated steps and V(s_T) are computed after the loop,
        in one batch (the same numbers, much faster)."""
        cfg, envs, dev = self.cfg, self.envs, self.device
        T, N, A, D = cfg.rollout, envs.num_envs, envs.act_dim, envs.obs_dim
        buf = dict(obs=np.zeros((T, N, D), np.float32), act=np.zeros((T, N, A), np.float32),
                   logp=np.zeros((T, N), np.float32), hidden=np.zeros((T, N, cfg.hidden), np.float32),
                   start=np.zeros((T, N), np.float32), final_obs=np.zeros((T, N, D), np.float32),
                   n_prev=np.zeros((T, N, A), np.float32),
                   reward=np.zeros((T, N)), terminated=np.zeros((T, N), bool), truncated=np.zeros((T, N), bool))
        for t in range(T):
            if cfg.gru:   # zero the hidden state where an episode begins
                self.h = self.h * torch.as_tensor(1.0 - self.start, device=dev).unsqueeze(-1)
                buf["hidden"][t] = self.h.cpu().numpy()
            buf["obs"][t], buf["start"][t] = self.obs, self.start
            mean, std, self.h = self.actor(torch.as_tensor(self.obs, device=dev), self.h)
            mean, std, n = mean.cpu().numpy(), std.cpu().numpy(), self.draw()
            a = mean + std * n                                       # a = mean + std * n_t
            buf["act"][t], buf["n_prev"][t] = a, self.n_prev
            if self.likelihood in ("recomputed", "stored"):
                mean, std = ou_conditional(mean, std, self.n_prev, self.start, self.rho)
            buf["logp"][t] = (-0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
            self.n_prev = n
            self.obs, reward, term, trunc, info = envs.step(a)
            buf["reward"][t] = reward * cfg.reward_scale
            buf["terminated"][t], buf["truncated"][t] = term, trunc
            buf["final_obs"][t, trunc] = info["final_obs"][trunc]    # to bootstrap the time limit
            done = info["done"]
            if self.noise is not None:
                self.noise.reset(done)
            self.start = done.astype(np.float32)
            self.n_prev[done] = 0.0
            if log.step(info, N):
                return None
        for k in ("obs", "act", "hidden"):   # each step's previous one: the rows shifted, the last rollout's in front
            buf["prev_" + k] = np.concatenate([self.prev[k][None], buf[k][:-1]])
        self.prev = {k: buf[k][-1].copy() for k in ("obs", "act", "hidden")}
        buf["first"] = np.zeros((T, N), np.float32)
        buf["first"][0] = 1.0                # the rollout's first step
        V = lambda x: self.critic(torch.as_tensor(x, device=dev)).cpu().numpy()
        buf["value"] = V(buf["obs"].reshape(T * N, D)).reshape(T, N)
        buf["final_value"] = np.zeros((T, N), np.float32)
        if buf["truncated"].any():
            buf["final_value"][buf["truncated"]] = V(buf["final_obs"][buf["truncated"]])
        buf["last_value"] = V(self.obs)
        return buf

    def advantages(self, buf):
        """GAE on the rollout; returns the tensors the update needs."""
        cfg, dev = self.cfg, self.device
        adv, v_target = gae(buf["reward"], buf["value"], buf["terminated"], buf["truncated"],
                            buf["final_value"], buf["last_value"], cfg.gamma, cfg.gae_lambda)
        out = {k: torch.as_tensor(buf[k], device=dev) for k in ("obs", "act", "logp", "hidden", "start", "first",
                                                                "n_prev", "prev_obs", "prev_act", "prev_hidden")}
        out["adv"] = torch.as_tensor(adv, dtype=torch.float32, device=dev)
        out["v_target"] = torch.as_tensor(v_target, dtype=torch.float32, device=dev)
        return out

    def minibatches(self, buf):
        """One epoch of minibatches. Feed-forward: shuffled single transitions. GRU: the
        rollout of each env cut into chunks of cfg.chunk steps, shuffled as whole chunks
        (time-major (L, chunks, ...)), each with the hidden state stored at its first step
        (h0) and at the step before it (h_prev, for the recomputed OU likelihood)."""
        cfg = self.cfg
        keys = ("obs", "act", "logp", "adv", "v_target", "start", "first", "n_prev", "prev_obs", "prev_act")
        T, N = buf["logp"].shape
        if not cfg.gru:
            flat = {k: buf[k].reshape(T * N, *buf[k].shape[2:]) for k in keys}
            order = torch.as_tensor(self.rng.permutation(T * N), device=self.device)
            for i in range(0, T * N, cfg.minibatch):
                yield {k: v[order[i:i + cfg.minibatch]] for k, v in flat.items()}
            return
        L = cfg.chunk
        C = T // L * N                                       # chunk c = (k, n): steps kL..kL+L-1 of env n
        seq = {k: buf[k].reshape(T // L, L, N, *buf[k].shape[2:]).transpose(0, 1).reshape(L, C, *buf[k].shape[2:])
               for k in keys}
        h0, h_prev = buf["hidden"][::L].reshape(C, -1), buf["prev_hidden"][::L].reshape(C, -1)
        order = torch.as_tensor(self.rng.permutation(C), device=self.device)
        per = max(1, cfg.minibatch // L)
        for i in range(0, C, per):
            idx = order[i:i + per]
            mb = {k: v[:, idx] for k, v in seq.items()}
            mb["h0"], mb["h_prev"] = h0[idx], h_prev[idx]
            yield mb

    def evaluate_actions(self, mb):
        """New log-probs, entropies and values of a minibatch, flattened to (B,). With the
        recomputed OU likelihood the policy also runs on each step's previous state (for
        the GRU: the step before each chunk from its stored input state, then the chunk),
        so that n_{t-1} = (a_{t-1} - mean(s_{t-1})) / std(s_{t-1}) carries the gradient."""
        recompute = self.likelihood == "recomputed"
        if self.cfg.gru:                 # chunks replayed from their stored hidden state h0
            mean, std = self.actor.forward_sequence(mb["obs"], mb["h0"], mb["start"])
            if recompute:                # the step before each chunk from its stored input state, then the chunk's
                m0, s0, _ = self.actor(mb["prev_obs"][0], mb["h_prev"])
                prev_mean, prev_std = torch.cat([m0[None], mean[:-1]]), torch.cat([s0[None], std[:-1]])
        elif recompute:                  # s_t and s_{t-1} in one batch
            mean, std, _ = self.actor(torch.cat([mb["obs"], mb["prev_obs"]]))
            (mean, prev_mean), (std, prev_std) = mean.chunk(2), std.chunk(2)
        else:
            mean, std, _ = self.actor(mb["obs"])
        if self.likelihood in ("recomputed", "stored"):
            n_prev = mb["n_prev"]
            if recompute:   # at a rollout's first step the previous step is the previous rollout's, taken with
                # older parameters: its draw is data, as the stored hidden state is
                n_prev = torch.where(mb["first"].unsqueeze(-1) > 0, n_prev, (mb["prev_act"] - prev_mean) / prev_std)
            mean, std = ou_conditional(mean, std, n_prev, mb["start"], self.rho)
        logp = gaussian_logp(mb["act"], mean, std).reshape(-1)
        return logp, gaussian_entropy(std).reshape(-1), self.critic(mb["obs"].reshape(-1, mb["obs"].shape[-1]))

    def update(self, buf):
        """cfg.epochs passes of minibatch Adam steps on the loss of Eq. 7."""
        cfg, stats = self.cfg, {}
        for _ in range(cfg.epochs):
            for mb in self.minibatches(buf):
                logp, entropy, value = self.evaluate_actions(mb)
                adv = mb["adv"].reshape(-1)
                if cfg.norm_adv and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                loss, stats = ppo_loss(logp, mb["logp"].reshape(-1), adv, value, mb["v_target"].reshape(-1),
                                       entropy, cfg.clip_eps, cfg.vf_coef, cfg.ent_coef)
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
                self.opt.step()
        return stats


def train_ppo(cfg, envs, log, rng, device, env_seed=None):
    """Algorithm 1 of the paper: alternate rollouts and PPO updates until the budget
    ends. Returns the networks' state dicts."""
    agent, walls = PPOAgent(cfg, envs, rng, device, env_seed), WallCurriculum(cfg, envs)
    while True:
        if cfg.anneal_lr:   # to 0 at the end of whichever budget ends first
            frac = max(0.0, 1.0 - log.budget_used())
            for g in agent.opt.param_groups:
                g["lr"] = frac * cfg.lr
        log.checkpoint(agent.actor)
        walls(log.env_steps)
        buf = agent.rollout(log)
        if buf is None:
            return dict(actor=agent.actor.state_dict(), critic=agent.critic.state_dict())
        log.update_stats = agent.update(agent.advantages(buf))


# --------------------------------------------------------------------------------------
# §5.3: DDPG, the off-policy baseline (Lillicrap et al. 2016): deterministic actor, Q
# critic, replay buffer, target networks with soft updates, OU exploration noise.
# --------------------------------------------------------------------------------------
class DDPGActor(nn.Module):
    """mu(s) = tanh(FC(FC(s) + ReLU, FC + ReLU))."""

    def __init__(self, obs_dim, act_dim, width):
        super().__init__()
        self.net = nn.Sequential(layer_init(nn.Linear(obs_dim, width)), nn.ReLU(), layer_init(nn.Linear(width, width)),
                                 nn.ReLU(), layer_init(nn.Linear(width, act_dim), 0.01), nn.Tanh())

    def forward(self, obs, h=None):
        return self.net(obs)


def soft_update(target, source, tau):
    """theta_target <- tau * theta + (1 - tau) * theta_target, parameter by parameter."""
    with torch.no_grad():   # one fused call for all parameters: tp + tau * (p - tp)
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


class ReplayBuffer:
    """A numpy ring of transitions (s, a, r, s', terminated). s' is the final observation
    when an episode ended, and only termination (not truncation) cuts the bootstrap."""

    def __init__(self, size, obs_dim, act_dim):
        self.size, self.n, self.i = size, 0, 0
        self.obs = np.zeros((size, obs_dim), np.float32)
        self.next_obs = np.zeros((size, obs_dim), np.float32)
        self.act = np.zeros((size, act_dim), np.float32)
        self.rew = np.zeros(size, np.float32)
        self.term = np.zeros(size, np.float32)

    def add(self, obs, act, rew, next_obs, term):
        k = len(obs)
        idx = (self.i + np.arange(k)) % self.size
        self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx], self.term[idx] = obs, act, rew, next_obs, term
        self.i, self.n = (self.i + k) % self.size, min(self.n + k, self.size)

    def sample(self, rng, batch, device):
        idx = rng.integers(self.n, size=batch)
        t = lambda x: torch.as_tensor(x[idx], device=device)
        return t(self.obs), t(self.act), t(self.rew), t(self.next_obs), t(self.term)


@torch.no_grad()
def bellman_target(r, term, s2, actor_t, critics_t, gamma):
    """y = r + gamma (1 - terminated) Q'(s', mu'(s')) with the target networks; with two
    target critics (twin_q) the smaller of their values, against overestimation."""
    a2 = actor_t(s2)
    return r + gamma * (1.0 - term) * torch.stack([q(s2, a2) for q in critics_t]).min(0).values


def ddpg_update(batch, actor, critics, actor_t, critics_t, opt_a, opt_c, cfg):
    """One gradient step on a replay batch (s, a, r, s', terminated): the critics (with
    twin_q both, on the one target) towards the Bellman target, then the actor up the
    first critic's dQ/da, then each target network a soft step towards its own network.
    Returns the critic loss (the mean over the critics) and the actor loss."""
    s, a, r, s2, d = batch
    y = bellman_target(r, d, s2, actor_t, critics_t, cfg.gamma)
    c_loss = sum(((q(s, a) - y) ** 2).mean() for q in critics)
    opt_c.zero_grad()
    c_loss.backward()
    opt_c.step()
    critics[0].requires_grad_(False)   # the actor's step needs dQ/da, not the critic's weight gradients
    a_loss = -critics[0](s, actor(s)).mean()
    opt_a.zero_grad()
    a_loss.backward()
    opt_a.step()
    critics[0].requires_grad_(True)
    for target, net in zip([actor_t] + critics_t, [actor] + critics):
        soft_update(target, net, cfg.tau)
    return dict(q_loss=c_loss.item() / len(critics), actor_loss=a_loss.item())


def train_ddpg(cfg, envs, log, rng, device, env_seed=None):
    """Act with mu(s) + OU noise, store every transition, and after learning_starts env
    steps take updates_per_step gradient steps per vector step. With twin_q a second
    critic (saved as critic2). Returns the state dicts."""
    N, A = envs.num_envs, envs.act_dim
    actor = DDPGActor(envs.obs_dim, A, cfg.ddpg_hidden).to(device)
    make_q = lambda: Critic(envs.obs_dim, cfg, act_dim=A, width=cfg.ddpg_hidden).to(device)
    critics = [make_q() for _ in range(1 + cfg.twin_q)]
    actor_t, critics_t = copy.deepcopy(actor), copy.deepcopy(critics)
    opt_a = torch.optim.Adam(actor.parameters(), lr=cfg.lr, fused=cfg.device == "cpu")
    opt_c = torch.optim.Adam([w for q in critics for w in q.parameters()], lr=cfg.lr, fused=cfg.device == "cpu")
    buffer = ReplayBuffer(min(cfg.buffer_size, cfg.steps + N), envs.obs_dim, A)
    noise = OUNoise((N, A), replace(cfg, ou_theta=cfg.ddpg_ou_theta), rng, unit=False)
    obs, _ = envs.reset(seed=env_seed)
    walls = WallCurriculum(cfg, envs)
    while True:
        log.checkpoint(actor)
        walls(log.env_steps)
        if log.env_steps < cfg.learning_starts:
            a = rng.uniform(-1.0, 1.0, (N, A))
            noise()   # keep the noise stream aligned whatever learning_starts is
        else:
            with torch.no_grad():
                mu = actor(torch.as_tensor(obs, device=device)).cpu().numpy()
            a = np.clip(mu + noise(), -1.0, 1.0)
        next_obs, reward, term, trunc, info = envs.step(a)
        buffer.add(obs, a, reward * cfg.reward_scale, info["final_obs"], term)
        noise.reset(info["done"])
        obs = next_obs
        if log.step(info, N):
            nets = dict(actor=actor.state_dict(), critic=critics[0].state_dict())
            return dict(nets, critic2=critics[1].state_dict()) if cfg.twin_q else nets
        if log.env_steps < cfg.learning_starts:
            continue
        for _ in range(cfg.updates_per_step):
            log.update_stats = ddpg_update(buffer.sample(rng, cfg.minibatch, device), actor, critics, actor_t,
                                           critics_t, opt_a, opt_c, cfg)


# --------------------------------------------------------------------------------------
# §5: the training curve, the evaluation (25 deterministic episodes with
# seeded start and goal jitter) and the run record.
# --------------------------------------------------------------------------------------
CURVE = ["episode", "env_steps", "return", "success", "collision", "steps", "path_length",
         "flight_length", "ground_length", "energy_J", "mode_switches", "smoothness", "end_x", "end_y", "end_z"]
EVALS = ["env_steps", "episodes", "success_rate", "collision_rate", "mean_return", "mean_energy_J",
         "mean_flight_length"]
METRICS = ["return", "success", "collision", "truncated", "steps", "path_length", "flight_length",
           "ground_length", "energy_J", "mode_switches", "smoothness"]


class RunLog:
    """Counts env steps and finished episodes, writes curve.csv row by row, keeps the
    tqdm bar, and says when the budget (episodes, steps or seconds) has ended."""

    def __init__(self, cfg, curve_path=None, evaluator=None):
        self.cfg, self.env_steps, self.rows, self.stop_reason = cfg, 0, [], None
        self.evaluator, self.evals, self.next_eval = evaluator, [], 0
        self.t0 = self.last_post = time.time()
        self.update_stats = {}
        self.file = open(curve_path, "w", newline="") if curve_path else None
        if self.file:
            self.writer = csv.writer(self.file)
            self.writer.writerow(CURVE)
        # the bar counts episodes, or env steps where the step budget can end the run first
        self.by_steps = cfg.steps < cfg.episodes * cfg.max_steps
        self.bar = tqdm(total=cfg.steps if self.by_steps else cfg.episodes, unit="step" if self.by_steps else "ep",
                        disable=not cfg.progress, dynamic_ncols=True, unit_scale=self.by_steps,
                        desc=f"{variant_name(cfg)} env {cfg.env} seed {cfg.seed}")

    def step(self, info, n):
        """Record one vector step of n env steps; True when the budget has ended."""
        self.env_steps += n
        done = np.flatnonzero(info["done"])
        fin = info.get("final", {})
        for i in done:
            if len(self.rows) >= self.cfg.episodes:
                break
            row = ([len(self.rows) + 1, self.env_steps] + [round(fin[k][i].item(), 4) for k in CURVE[2:-3]]
                   + [round(float(v), 3) for v in fin["position"][i]])
            row = [int(v) if isinstance(v, bool) else v for v in row]
            self.rows.append(row)
            if self.file:
                self.writer.writerow(row)
        if self.by_steps:
            self.bar.update(min(n, self.cfg.steps - self.bar.n))
        elif len(done):
            self.bar.update(min(len(done), self.cfg.episodes - self.bar.n))
        now = time.time()
        if now - self.last_post > 1.0 and self.rows:
            if self.file:
                self.file.flush()
            recent = self.rows[-100:]
            self.bar.set_postfix(success=f"{np.mean([r[3] for r in recent]):.2f}",
                                 ret=f"{np.mean([r[2] for r in recent]):.0f}",
                                 sps=f"{self.env_steps / (now - self.t0):.0f}")
            self.last_post = now
        if len(self.rows) >= self.cfg.episodes:
            self.stop_reason = "episodes"
        elif self.env_steps >= self.cfg.steps:
            self.stop_reason = "steps"
        elif self.cfg.seconds and now - self.t0 >= self.cfg.seconds:
            self.stop_reason = "seconds"
        return self.stop_reason is not None

    def budget_used(self):
        """The share of the budget used so far: of whichever of episodes, env steps and
        seconds is nearest its end."""
        used = [len(self.rows) / self.cfg.episodes, self.env_steps / self.cfg.steps]
        if self.cfg.seconds:
            used.append((time.time() - self.t0) / self.cfg.seconds)
        return min(1.0, max(used))

    def checkpoint(self, actor):
        """Between updates: the deterministic evaluation every cfg.eval_every env steps
        (success from the fixed start against env steps, the learning study's curve)."""
        if self.evaluator is None or not self.cfg.eval_every or self.env_steps < self.next_eval:
            return
        self.next_eval = self.env_steps + self.cfg.eval_every
        s = self.evaluator(actor)["summary"]
        self.evals.append([self.env_steps, len(self.rows)] + [s[k] for k in EVALS[2:]])

    def close(self):
        self.bar.close()
        if self.file:
            self.file.close()


def act_deterministic(actor, obs, h):
    """The evaluation action: the Gaussian's mean (PPO) or mu(s) (DDPG)."""
    if isinstance(actor, Actor):
        mean, _, h = actor(obs, h)
        return mean, h
    return actor(obs), h


@torch.no_grad()
def evaluate(actor, env, seed, device, gamma=None):
    """Run one deterministic episode in each of env.num_envs envs (reset with seed, so the
    jittered starts and goals are the same for every policy). Returns the per-episode
    metrics and paths, and their summary; with gamma also each episode's discounted
    return ("discounted_returns", which eval.json does not keep)."""
    obs, info = env.reset(seed=seed)
    N = env.num_envs
    paths = [[p] for p in np.asarray(info["position"]).tolist()] if "position" in info else [[] for _ in range(N)]
    episodes, active = [None] * N, np.ones(N, bool)
    h = torch.zeros(N, getattr(actor, "hidden", 1), device=device)
    discounted, t = np.zeros(N), 0
    while active.any():
        a, h = act_deterministic(actor, torch.as_tensor(obs, device=device), h)
        obs, reward, _, _, info = env.step(a.cpu().numpy())
        if gamma is not None:   # the reward of the step that ends an episode counts, none after it
            discounted += np.where(active, gamma ** t * reward, 0.0)
        t += 1
        done = info["done"]
        pos = np.where(done[:, None], info["final"]["position"], info["position"]) if done.any() else info["position"]
        for i in np.flatnonzero(active):
            paths[i].append(pos[i].tolist())
            if done[i]:
                m = {k: info["final"][k][i].item() for k in METRICS}
                episodes[i] = dict(m, path=[[round(v, 3) for v in p] for p in paths[i]])
                active[i] = False
    ev = dict(seed=seed, episodes=episodes, summary=summarise(episodes))
    return dict(ev, discounted_returns=discounted.tolist()) if gamma is not None else ev


def summarise(episodes):
    """Success rate, means over all episodes, and path metrics over the successful ones."""
    mean = lambda k, eps: float(np.mean([e[k] for e in eps])) if eps else None
    s = dict(n=len(episodes), success_rate=mean("success", episodes), collision_rate=mean("collision", episodes))
    for k in ("return", "steps", "path_length", "flight_length", "ground_length", "energy_J", "smoothness",
              "mode_switches"):
        s["mean_" + k] = mean(k, episodes)
    wins = [e for e in episodes if e["success"]]
    for k in ("path_length", "flight_length", "ground_length", "energy_J"):
        s["success_mean_" + k] = mean(k, wins)
    return s


def run_label(cfg):
    """The variant of a run's config dict, marked when DDPG ran with --twin-q (not the
    paper's DDPG: the report keeps it out of DDPG's cells)."""
    return cfg["variant"] + ("+twin-q" if cfg.get("twin_q") else "")


def summary_line(cfg, ev, map_seed=None):
    s = ev["summary"]
    where = f"env {cfg['env']}" + (f" (map seed {map_seed})" if map_seed is not None else "")
    return (f"{run_label(cfg)} {where} seed {cfg['seed']}: success {100 * s['success_rate']:.1f} % | "
            f"return {s['mean_return']:.1f} | energy {s['mean_energy_J'] / 1000:.2f} kJ | "
            f"path {s['mean_path_length']:.1f} m (flight {s['mean_flight_length']:.1f} m)")


def build_actor(model, obs_dim, act_dim, cfg):
    """The actor of a saved model (model.pt), ready to evaluate."""
    actor = DDPGActor(obs_dim, act_dim, cfg.ddpg_hidden) if cfg.algo == "ddpg" else Actor(obs_dim, act_dim, cfg)
    actor.load_state_dict(model["actor"])
    return actor.eval()


def versions():
    """The library versions, and the CPU's vector extension that torch's kernels use (the
    same seed gives the same numbers only on a machine with the same one)."""
    import matplotlib
    import tqdm as tqdm_module
    return dict(python=platform.python_version(), numpy=np.__version__, torch=torch.__version__,
                matplotlib=matplotlib.__version__, tqdm=tqdm_module.__version__,
                cpu_capability=torch.backends.cpu.get_cpu_capability())


def git_commit():
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=HERE, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=HERE,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (out.stdout.strip() + ("+dirty" if dirty else "")) if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def source_hashes():
    """sha256 of the code a run depends on (exact reproduction needs the same env.py)."""
    import hashlib
    env_file = Path(sys.modules["env"].__file__) if "env" in sys.modules else HERE / "env.py"   # make_env's env.py
    files = {"ippo.py": Path(__file__), "env.py": env_file}
    return {k: hashlib.sha256(p.read_bytes()).hexdigest() for k, p in files.items() if p.is_file()}


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)


def seed_everything(cfg):
    """One seed for every random source, each with a stream of its own (numpy's
    SeedSequence spawns them, so the env's start jitter and the trainer's noise share
    no bits): torch's generator (network initialisation), the env (the returned env
    seed, for its factory and its reset) and the trainer's numpy generator (action and
    OU noise, minibatch order, replay sampling, DDPG's random actions). torch runs on
    cfg.threads threads. Returns (the trainer's generator, the env seed)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    env_stream, trainer_stream = np.random.SeedSequence(cfg.seed).spawn(2)
    return np.random.default_rng(trainer_stream), int(env_stream.generate_state(1)[0])


def train(cfg, out=None, env_fn=None, evaluation=True, announce=False):
    """Train one run, evaluate it, and with out write its run record. env_fn(num_envs,
    seed, evaluation) builds the envs (default: make_env on cfg). The record is written
    into a hidden temporary directory beside out and renamed to out at the very end, so
    a run cut off midway leaves nothing that looks finished. Returns a dict with the
    curve rows, the evaluation (None with evaluation=False, for bench) and the meta data.
    announce: say on stderr which budget will end the run, once the envs are built."""
    cfg = replace(cfg, ou=cfg.ou or cfg.algo == "ddpg")   # DDPG explores with OU noise
    if cfg.variant not in ("", "custom") and cfg.variant != variant_name(cfg):
        fail(f"variant {cfg.variant} does not match the flags (use Config(**VARIANTS[name], ...))")
    cfg = replace(cfg, variant=variant_name(cfg))
    check_config(cfg)
    final = Path(out) if out else None
    if final is not None and final.exists() and (not final.is_dir() or any(final.iterdir())):
        fail(f"{final} already exists; choose another --out or remove it")
    unseen_seeds = range(1, cfg.unseen_maps + 1) if env_fn is None and evaluation else ()
    env_fn = env_fn or (lambda n, seed, evaluation: make_env(cfg, n, seed, evaluation))
    provenance = dict(git_commit=git_commit(), source_sha256=source_hashes())   # of the code that runs
    # seeding, device, envs
    rng, env_seed = seed_everything(cfg)
    device = torch.device(cfg.device)
    envs = env_fn(cfg.num_envs, env_seed, False)
    eval_env = env_fn(cfg.eval_episodes, cfg.eval_seed, True) if evaluation else None
    if final is not None:   # only now, so that a failed start leaves nothing behind
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=final.parent))
    evaluator = lambda actor: evaluate(actor, eval_env, cfg.eval_seed, device)
    log = RunLog(cfg, tmp / "curve.csv" if final else None, evaluator if evaluation else None)
    if announce:
        print(f"ippo.py train: {budget_text(cfg)}", file=sys.stderr, flush=True)
    t0 = time.time()
    try:
        nets = (train_ddpg if cfg.algo == "ddpg" else train_ppo)(cfg, envs, log, rng, device, env_seed)
    finally:
        log.close()
    wall = time.time() - t0
    model = dict(config=asdict(cfg), obs_dim=envs.obs_dim, act_dim=envs.act_dim, **nets)
    # evaluation: a fresh env with the fixed evaluation seed
    actor = build_actor(model, envs.obs_dim, envs.act_dim, cfg).to(device)
    ev = evaluator(actor) if evaluation else None
    unseen = [dict(map_seed=k, summary=evaluate(actor, make_env(cfg, cfg.eval_episodes, cfg.eval_seed, True, k),
                                                cfg.eval_seed, device)["summary"]) for k in unseen_seeds]
    meta = dict(versions(), **provenance,
                hostname=socket.gethostname(), platform=platform.platform(), command=" ".join(sys.argv),
                started=time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t0)), wall_time_s=wall,
                env_steps=log.env_steps, episodes=len(log.rows), steps_per_second=log.env_steps / max(wall, 1e-9),
                budget=dict(episodes=cfg.episodes, steps=cfg.steps, seconds=cfg.seconds),
                stop_reason=log.stop_reason, threads=cfg.threads, device=cfg.device,
                last_update=log.update_stats)
    if final is not None:
        torch.save(model, tmp / "model.pt")
        write_json(tmp / "config.json", asdict(cfg))
        write_json(tmp / "eval.json", ev)
        if unseen:
            write_json(tmp / "unseen.json", unseen)
        if log.evals:
            with open(tmp / "evals.csv", "w", newline="") as f:
                csv.writer(f).writerows([EVALS] + log.evals + [[log.env_steps, len(log.rows)]
                                                                + [ev["summary"][k] for k in EVALS[2:]]])
        write_json(tmp / "meta.json", meta)   # written last of all: a finished record has it
        if final.exists():
            final.rmdir()
        os.chmod(tmp, 0o755)
        os.rename(tmp, final)
    return dict(cfg=cfg, curve=log.rows, eval=ev, meta=meta, model=model)


# What a run trained before a field existed had in effect, where that is not today's default
# (env.py's sigma was 0.5 before --sigma-over; goal_local was 0 before --goal-local existed;
# its offset had the z part before --goal-local-z).
UNRECORDED = {"sigma_over": 0.5, "goal_local": 0.0, "goal_local_z": True}
# Values that a record names by an older name: before the recomputed OU likelihood existed,
# "conditional" was the likelihood with n_{t-1} as stored while acting.
RENAMED = {("ou_likelihood", "conditional"): "stored"}


def recorded_config(d):
    """The Config a run was trained with, from its recorded dict (config.json, or the one in
    model.pt): a field it does not record counts as what was in effect then: its env_kwargs'
    value if they set it (an env override from before the flag, e.g. section 11's goal_local_z),
    else UNRECORDED's, else today's default."""
    names = {f.name for f in fields(Config)}
    try:
        overrides = dict(json.loads(d.get("env_kwargs") or "{}"))
    except (ValueError, TypeError):   # not a JSON object: train refuses it, and eval's env says so in one line
        overrides = {}
    merged = {k: RENAMED.get((k, v), v) for k, v in {**UNRECORDED, **overrides, **d}.items() if k in names}
    return Config(**merged)


def load_run(run):
    """Config, model dict and stored eval.json (or None) of a finished run directory;
    one-line errors for a missing or corrupt one."""
    run = Path(run)
    if not run.is_dir():
        fail(f"no run directory {run}")
    for name in ("config.json", "model.pt", "meta.json"):
        if not (run / name).is_file():
            fail(f"{run} is not a finished run ({name} missing)")
    try:
        model = torch.load(run / "model.pt", map_location="cpu", weights_only=True)
        assert {"actor", "obs_dim", "act_dim", "config"} <= set(model), "model.pt lacks its networks or config"
        cfg = recorded_config(model["config"])   # model.pt is self-contained
        stored = json.loads((run / "eval.json").read_text()) if (run / "eval.json").is_file() else None
    except Exception as e:  # any unreadable file: report it in one line
        fail(f"{run} is corrupt ({type(e).__name__}: {str(e)[:80]})")
    return cfg, model, stored


def run_kernels(run):
    """The CPU kernels (torch's vector extension) a run was recorded with, or None."""
    try:
        return json.loads((Path(run) / "meta.json").read_text()).get("cpu_capability")
    except (OSError, ValueError, AttributeError):
        return None


def compare_evaluations(new, stored, recorded_kernels, rtol=1e-5):
    """How a re-evaluation compares with the stored eval.json: identical; or, on a machine
    with other CPU kernels (whose floating-point sums differ in the last bits), equal within
    rtol of every summary value; or different (the code or a library changed since)."""
    here = torch.backends.cpu.get_cpu_capability()
    if new == stored:
        return "identical to the stored eval.json"
    gaps = [abs(new["summary"][k] - v) / max(1.0, abs(v)) for k, v in stored["summary"].items()
            if isinstance(v, (int, float)) and isinstance(new["summary"].get(k), (int, float))]
    same_outcomes = [e["success"] for e in new["episodes"]] == [e["success"] for e in stored["episodes"]]
    gap = max(gaps, default=0.0)
    kernels = f"recorded with {recorded_kernels or 'unrecorded'} kernels, this machine has {here}"
    if recorded_kernels != here and same_outcomes and gap <= rtol:
        return f"matches the stored eval.json within floating-point tolerance (largest relative summary difference {gap:.2g}; {kernels})"
    return (f"DIFFERS from the stored eval.json (largest relative summary difference {gap:.3g}; {kernels}"
            + (": the code or a library changed since the run, meta.json has its commit and versions)"
               if recorded_kernels == here else ")"))


@torch.no_grad()
def start_value(cfg, model, actor, env):
    """The trained critic's value of the evaluation's start states, in reward units (the
    reward_scale undone), discounted by gamma: V(s0) for PPO (the value of its stochastic
    training policy), Q(s0, mu(s0)) for DDPG (with twin_q the smaller of its two critics').
    Set beside the discounted return the policy earns from there, it shows whether the
    critic knows what its policy is worth (README, learning study section 14: DDPG's does not)."""
    ddpg = cfg.algo == "ddpg"
    obs, _ = env.reset(seed=cfg.eval_seed)   # the evaluation's own start states
    s = torch.as_tensor(obs)
    values = []
    for key in ("critic", "critic2"):
        if key in model:
            critic = Critic(model["obs_dim"], cfg, act_dim=model["act_dim"] if ddpg else 0,
                            width=cfg.ddpg_hidden if ddpg else None)
            critic.load_state_dict(model[key])
            values.append(critic(s, actor(s)) if ddpg else critic(s))
    return torch.stack(values).min(0).values.numpy() / cfg.reward_scale


def check_output_file(path, what, suffixes=None):
    """Fail at once, before any work, if path cannot be written: a missing folder, a folder
    in its place, or (with suffixes) a file type that cannot be written."""
    path = Path(path)
    if not path.parent.is_dir():
        fail(f"{what}: no folder {path.parent} to write {path.name} into")
    if path.is_dir():
        fail(f"{what}: {path} is a folder, not a file")
    if suffixes and path.suffix.lower().lstrip(".") not in suffixes:
        fail(f"{what}: cannot write a {path.suffix or 'suffix-less'} file ({path.name}): use one of "
             + ", ".join("." + x for x in suffixes))


def check_map_seed(map_seed, what):
    if map_seed is not None and map_seed < 0:
        fail(f"{what} --map-seed must be >= 0 (an unseen map), got {map_seed}")


FIGURE_TYPES = ("png", "pdf", "svg")


def eval_run(run, map_seed=None, episodes=None, save=None):
    """Re-evaluate a saved run: on its paper map (map_seed None) or an unseen map of the
    same generator. With the defaults it reproduces the stored eval.json exactly."""
    check_map_seed(map_seed, "eval")
    if save:
        check_output_file(save, "eval --save")
    cfg, model, stored = load_run(run)
    if episodes is not None:
        cfg = replace(cfg, eval_episodes=episodes)
    torch.set_num_threads(cfg.threads)
    try:
        actor = build_actor(model, model["obs_dim"], model["act_dim"], cfg)
    except Exception as e:
        fail(f"{run}: model.pt does not fit its config ({type(e).__name__})")
    env = make_env(cfg, cfg.eval_episodes, cfg.eval_seed, evaluation=True, map_seed=map_seed)
    if env.obs_dim != model["obs_dim"]:   # e.g. a config edited by hand: goal_local and goal_local_z change the state
        fail(f"{run}: the policy takes {model['obs_dim']} inputs but its config (goal_local {cfg.goal_local:g}, "
             f"goal_local_z {cfg.goal_local_z}" + (f", env_kwargs {cfg.env_kwargs}" if cfg.env_kwargs else "")
             + f") gives {env.obs_dim}: model.pt and its config disagree")
    ev = evaluate(actor, env, cfg.eval_seed, torch.device("cpu"), gamma=cfg.gamma)
    discounted = np.array(ev.pop("discounted_returns"))   # printed below, not a field of eval.json
    if map_seed is not None:
        ev["map_seed"] = map_seed
    if save:
        write_json(save, ev)
    if stored is not None and map_seed is None and episodes in (None, len(stored["episodes"])):
        print(f"{run}: {compare_evaluations(json.loads(json.dumps(ev)), stored, run_kernels(run))}")
    try:
        assert "critic" in model, "model.pt has no critic"
        v = start_value(cfg, model, actor, env).mean()
        which = " (its first critic only: model.pt has no critic2)" if cfg.twin_q and "critic2" not in model else ""
        print(f"critic's value of the {len(discounted)} start states{which}: mean {v:,.0f}; the policy's return from "
              f"them, discounted by gamma {cfg.gamma:g}: mean {discounted.mean():,.0f} (undiscounted "
              f"{ev['summary']['mean_return']:,.0f})")
    except Exception as e:   # a record without its critic, or a critic that does not fit its config
        print(f"critic's value of the start states: not available ({type(e).__name__}: {str(e)[:60]})")
    print(summary_line(asdict(cfg), ev, map_seed))
    return ev


# --------------------------------------------------------------------------------------
# §5.2-5.3 experiments: figures and tables read from run records only (the learning
# study's own tools are in results/study/study.py): the job grid, Figures 11-17, Tables 1-5.
# --------------------------------------------------------------------------------------
def read_table(path):
    """A CSV written by train as a dict of float arrays, one per column."""
    with open(path) as f:
        rows = list(csv.reader(f))
    return {k: np.array([float(r[i]) if r[i] not in ("", "None") else np.nan for r in rows[1:]])
            for i, k in enumerate(rows[0])}


def timed_run(name, seconds, env_id=3, threads=1, **overrides):
    """seconds of training of variant name, no evaluation; its meta data (steps_per_second).
    DDPG starts learning after 2,048 env steps here (instead of learning_starts) so that
    its updates are timed too."""
    torch.optim.Adam([nn.Parameter(torch.zeros(1))])   # pay torch's one-off optimiser import before timing
    cfg = Config(env=env_id, episodes=NO_EPISODE_BUDGET, seconds=seconds, progress=False, threads=threads,
                 learning_starts=2048, **dict(VARIANTS[name], **overrides))
    return train(cfg, evaluation=False)["meta"]


def bench(seconds=4.0, variants=tuple(VARIANTS), env_id=3, threads=1, **overrides):
    """End-to-end training env-steps per second (rollouts and updates together) of each
    variant, seconds of training each (timed_run)."""
    from env import AmphibiousEnv
    env = AmphibiousEnv(env_id=env_id, num_envs=16, seed=0)
    rng, n, t = np.random.default_rng(0), 0, time.time()
    while time.time() - t < 1.0:
        env.step(rng.uniform(-1, 1, (16, 3)))
        n += 16
    print(f"Env {env_id}, 16 envs, {threads} torch thread(s); "
          f"env alone (random actions): {n / (time.time() - t):,.0f} steps/s")
    print(f"{'variant':<10} {'env steps':>10} {'seconds':>8} {'steps/s':>9}")
    for name in variants:
        m = timed_run(name, seconds, env_id, threads, **overrides)
        print(f"{name:<10} {m['env_steps']:>10,} {m['wall_time_s']:>8.1f} {m['steps_per_second']:>9,.0f}", flush=True)


# --------------------------------------------------------------------------------------
# The job grid of reproduce.sh (the paper's §5.2-5.3): the ablation (the five Table 3 variants on
# Env 3) and the comparison (IPPO, PPO and DDPG on Env 1-3; IPPO and PPO on Env 3 are
# the ablation's runs), every seed, one budget in env steps for every algorithm.
# --------------------------------------------------------------------------------------
PROFILES = {   # Config overrides of each profile; "seeds" is the default number of seeds
    "paper": dict(seeds=5, steps=500_000, eval_every=50_000, unseen_maps=3),
    "quick": dict(seeds=1, steps=200_000, eval_every=50_000, unseen_maps=2),
    "smoke": dict(seeds=1, steps=1_024, eval_every=512, unseen_maps=1, rollout=32, learning_starts=256,
                  max_steps=50, eval_episodes=5),
}
ABLATION = ["PPO", "PPO_ATTEN", "PPO_OU", "PPO_GRU", "IPPO"]
COMPARISON = ["DDPG", "PPO", "IPPO"]
# Env steps per second of a whole run (training and its evaluations, meta.json's wall time), two
# runs side by side on the 2-core machine (the paper grid's median, AVX512); only for the time
# estimate. Slowest first: the order of a seed's runs.
SPEED = {"DDPG": 2500, "IPPO": 3000, "PPO_ATTEN": 4400, "PPO_GRU": 4950, "PPO_OU": 9400, "PPO": 9700}
BENCH_REFERENCE = {"PPO": 11157, "IPPO": 3247}   # `ippo.py bench` env-steps/s on SPEED's machine, the other core idle


def machine_speed(runs, seconds=1.5):
    """Env-steps/s of each variant's whole run on this machine, two runs side by side: the
    median of the runs under runs finished on this host, else SPEED scaled by a short bench
    here (PPO for the feed-forward variants and DDPG, IPPO for those with a GRU or attention)."""
    measured = {}
    for m in (json.loads(p.read_text()) for p in Path(runs).glob("*/meta.json")):
        if m.get("hostname") == socket.gethostname() and m.get("env_steps", 0) > 10_000:
            variant = m.get("command", "").split("--variant ")[-1].split()[0] if "--variant " in m.get("command", "") else None
            if variant in SPEED:
                measured.setdefault(variant, []).append(m["steps_per_second"])
    if set(measured) >= set(SPEED):
        return {v: float(np.median(x)) for v, x in measured.items()}
    factor = {name: timed_run(name, seconds)["steps_per_second"] / ref for name, ref in BENCH_REFERENCE.items()}
    return {v: float(np.median(measured[v])) if v in measured else
            SPEED[v] * factor["IPPO" if v in ("IPPO", "PPO_GRU", "PPO_ATTEN") else "PPO"] for v in SPEED}


def run_seconds(kw, speed):
    return kw["steps"] / speed[kw["variant"]] + 5   # the speeds include the evaluations; 5 s start-up


def grid(profile, seeds=None):
    """[(run name, Config overrides)] of a profile: seed by seed, so that a grid cut off
    midway holds whole seeds, and within a seed the slowest runs first."""
    p = dict(PROFILES[profile])
    n = seeds or p["seeds"]
    del p["seeds"]
    pairs = [(v, 3) for v in ABLATION] + [("DDPG", 3)] + [(v, e) for e in (1, 2) for v in COMPARISON]
    pairs.sort(key=lambda ve: list(SPEED).index(ve[0]))
    return [(f"{v}-e{e}-s{s}", dict(variant=v, env=e, seed=s, episodes=10 ** 7, **p)) for s in range(n) for v, e in pairs]


MACHINE = {"progress", "threads", "device"}   # Config fields that do not change what a run learns


def stale_settings(run, kw):
    """The settings in which a finished run's config.json differs from what the grid
    would train now (the defaults with kw), e.g. after a default changed: [(field, then,
    now)]. A field the run does not record did not exist yet: it counts as what was in
    effect then (UNRECORDED), else as today's default; env.py's constants are not compared."""
    want = asdict(replace(Config(), **VARIANTS[kw["variant"]], **kw))
    try:
        have = json.loads((Path(run) / "config.json").read_text())
        assert isinstance(have, dict), "not a JSON object"
    except (OSError, ValueError, AssertionError) as e:
        fail(f"{run} has a meta.json but no readable config.json ({e}): move the run away and run again")
    then = asdict(recorded_config(have))
    moot = set() if want["algo"] == "ppo" and want["ou"] else {"ou_likelihood"}   # no PPO with OU noise: no such law
    return [(k, then[k], v) for k, v in want.items() if k not in MACHINE | moot and then[k] != v]


def job_lines(profile, seeds, runs, jobs=2, everything=False, measure=True):
    """One `ippo.py train` command per run not finished yet under runs (all with
    everything=True), and a one-line plan with a time estimate on stderr, from this
    machine's speed (machine_speed; with measure=False, SPEED's). A finished run trained
    with other settings stops it: counting it would mix two settings in one grid."""
    lines, todo_s, planned = [], 0.0, grid(profile, seeds)
    done = {name for name, _ in planned if (Path(runs) / name / "meta.json").is_file()}
    stale = [(name, d) for name, kw in planned if name in done and (d := stale_settings(Path(runs) / name, kw))]
    if stale:
        name, diff = stale[0]
        fail(f"{len(stale)} finished run(s) under {runs} were trained with other settings than the {profile} "
             f"profile's now ({name}: " + ", ".join(f"{k} {a!r}, now {b!r}" for k, a, b in diff[:3]) +
             (f" and {len(diff) - 3} more" if len(diff) > 3 else "") + "): move them away or pass another --runs folder")
    todo = [(name, kw) for name, kw in planned if everything or name not in done]
    slow = sum(run_seconds(kw, SPEED) for _, kw in todo) > 120   # worth a few seconds of measuring
    speed = machine_speed(runs) if measure and slow else SPEED
    for name, kw in todo:
        argv = [sys.executable, str(HERE / "ippo.py"), "train", "--no-progress"]
        argv += [x for k, v in kw.items() for x in ("--" + k.replace("_", "-"), str(v))] + ["--out", str(Path(runs) / name)]
        lines.append(shlex.join(argv))
        todo_s += run_seconds(kw, speed)
    total = len(planned)
    print(f"grid {profile}: {total} runs, {total - len(todo)} finished, {len(todo)} to do; "
          f"estimated {todo_s / max(1, min(jobs, len(todo))) / 60:.0f} min with {jobs} parallel jobs"
          + (" (this machine's speed)" if speed is not SPEED else ""), file=sys.stderr)
    return lines


def env_steps_so_far(run):
    """Env steps of a run in training: the last row of the curve.csv in its hidden partial folder."""
    for curve in Path(run).parent.glob(f".{Path(run).name}.partial-*/curve.csv"):
        with open(curve, "rb") as f:
            f.seek(max(0, curve.stat().st_size - 4096))
            rows = f.read().decode(errors="replace").strip().splitlines()
        try:
            return int(rows[-1].split(",")[1])
        except (IndexError, ValueError):   # no episode finished yet, or only the header
            return 0
    return 0


def todo_runs(todo):
    """The runs of a file of job_lines' commands: [(run folder, dict(variant, steps))]."""
    runs = []
    for line in Path(todo).read_text().splitlines():
        argv = shlex.split(line)
        arg = lambda name: argv[argv.index(name) + 1]
        runs.append((Path(arg("--out")), dict(variant=arg("--variant"), steps=int(arg("--steps")))))
    return runs


def grid_status(runs, elapsed):
    """One line on runs [(folder, kw)] in training for elapsed seconds: runs finished and
    training, env steps, time elapsed and to go (the share of the work done so far, each
    run weighted by its SPEED-estimated time, taken as the rate of what is left)."""
    done = total = steps = finished = training = 0
    for out, kw in runs:   # finished: its record is written (the last env step is followed by the evaluation)
        end = (out / "meta.json").is_file()
        k = kw["steps"] if end else min(kw["steps"], env_steps_so_far(out))
        finished, training = finished + end, training + (not end and k > 0)
        cost = run_seconds(kw, SPEED)
        done, total, steps = done + cost * k / kw["steps"], total + cost, steps + k
    to_go = f"about {elapsed * (total - done) / done / 60:.0f} min to go" if done else "estimating"
    return (f"grid: {finished} of {len(runs)} runs finished, {training} training; {steps / 1e6:.2f} of "
            f"{sum(kw['steps'] for _, kw in runs) / 1e6:.2f} M env steps; {elapsed / 60:.1f} min elapsed, {to_go}")


def watch(todo, every=60.0):
    """Every `every` seconds a grid_status line, until every run of the todo file has finished."""
    runs, t0 = todo_runs(todo), time.time()
    while runs:
        time.sleep(every)
        print(grid_status(runs, time.time() - t0), flush=True)
        if all((out / "meta.json").is_file() for out, _ in runs):
            return


# --------------------------------------------------------------------------------------
# The report: Figures 11-17 and Tables 1-5 from whatever runs exist, the
# paper's values beside ours, and what the paper lacks (bootstrap intervals across
# seeds, permutation tests, smoothness, unseen maps).
# --------------------------------------------------------------------------------------
PAPER = {   # the paper's Tables 4 and 5: path, flight, ground (m), energy (kJ), reward, success (%)
    (1, "DDPG"): (74.049, 69.748, 4.301, 19.052, 122.4, 82.6), (1, "PPO"): (76.041, 72.536, 3.505, 19.769, 120.6, 84.0),
    (1, "IPPO"): (79.164, 24.702, 54.462, 9.204, 162.2, 93.0), (2, "DDPG"): (83.927, 80.974, 2.953, 22.024, 112.6, 70.5),
    (2, "PPO"): (72.087, 69.675, 2.412, 18.945, 117.5, 73.3), (2, "IPPO"): (81.280, 39.705, 41.575, 12.661, 154.1, 89.0),
    (3, "DDPG"): (71.816, 68.985, 2.831, 18.778, 103.6, 66.0), (3, "PPO"): (73.086, 62.639, 10.447, 17.416, 113.2, 70.8),
    (3, "IPPO"): (75.181, 28.550, 46.631, 9.881, 152.3, 85.7)}
PAPER_ABLATION = {"PPO": (110, 70), "PPO_OU": (120, 72), "PPO_GRU": (130, 75), "PPO_ATTEN": (130, 80),
                  "IPPO": (150, 85)}   # read off the paper's Fig. 12 and 13: final reward, success %
REPORT = [   # (file, section title) in the order of the report's README.md
    ("fig11_maps", "Figure 11: the three maps"), ("table1_environment", "Table 1: the environment"),
    ("table2_hyperparameters", "Table 2: hyper-parameters (the defaults; the grid's budget is in the manifest)"),
    ("table3_ablation_variants", "Table 3: the ablation's variants"),
    ("fig12_ablation_reward", "Figure 12: ablation on Env 3, return per training episode"),
    ("fig13_ablation_success", "Figure 13: ablation on Env 3, success"),
    ("ablation_env3", "The ablation on Env 3: the deterministic evaluation (25 episodes per policy)"),
    ("fig14_paths_env1", "Figure 14: paths on Env 1 (green: ground, blue: flight)"),
    ("fig15_paths_env2", "Figure 15: paths on Env 2"), ("fig16_paths_env3", "Figure 16: paths on Env 3"),
    ("table4_paths_energy", "Table 4: path and energy of the successful episodes, and the energy-optimal planner"),
    ("table5_reward_success", "Table 5: average reward and success"),
    ("fig17_reward_success", "Figure 17: Table 5 as bars (hatched: the paper)"),
    ("smoothness", "Beyond the paper: smoothness and mode switches per episode"),
    ("unseen_maps", "Beyond the paper: unseen maps of the same generator"), ("runs", "Every run")]
FIGURES = [n for n, _ in REPORT if n.startswith("fig")]
TABLES = [n for n, _ in REPORT if not n.startswith("fig")]


def load_grid(runs):
    """Every finished run directly under runs (meta.json, written last, marks one)."""
    recs = []
    for d in sorted(p.parent for p in Path(runs).glob("*/meta.json") if not p.parent.name.startswith(".")):
        def rd(name):
            try:
                return json.loads((d / name).read_text()) if (d / name).is_file() else None
            except ValueError as e:
                fail(f"{d}/{name} is corrupt ({e}): move the run away, or train it again")
        cfg, ev = rd("config.json"), rd("eval.json")
        if not isinstance(cfg, dict) or not isinstance(ev, dict) or "summary" not in ev:
            fail(f"{d} has a meta.json but no readable config.json and eval.json: move the run away, or train it again")
        try:
            evals = read_table(d / "evals.csv") if (d / "evals.csv").is_file() else None
        except (ValueError, IndexError) as e:
            fail(f"{d}/evals.csv is corrupt ({e}): move the run away, or train it again")
        recs.append(dict(dir=d, env=cfg["env"], variant=run_label(cfg), seed=cfg["seed"], cfg=cfg, meta=rd("meta.json"),
                         eval=ev, s=ev["summary"], unseen=rd("unseen.json") or [], evals=evals))
    return recs


def best_evaluation(evals):
    """The best success % of a run's evaluations during training (evals.csv as read by
    read_table) and the env steps of its first occurrence; (None, None) without any."""
    if not evals or not len(evals["success_rate"]):
        return (None, None)
    i = int(np.nanargmax(evals["success_rate"]))
    return (100 * float(evals["success_rate"][i]), int(evals["env_steps"][i]))


def bootstrap_ci(x, n=10_000, seed=0):
    """95 % percentile bootstrap interval of the mean of x (x: one value per seed)."""
    x = np.asarray(x, float)
    if len(x) < 2:
        return (np.nan, np.nan)
    means = x[np.random.default_rng(seed).integers(0, len(x), (n, len(x)))].mean(1)
    return tuple(float(v) for v in np.percentile(means, [2.5, 97.5]))


def permutation_p(a, b, n=20_000, seed=0):
    """Two-sided permutation test of equal means of a and b (per-seed values): exact over
    every split of the pooled values when there are at most n splits, else n random ones."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not len(a) or not len(b):
        return np.nan
    pool, k = np.concatenate([a, b]), len(a)
    if math.comb(len(pool), k) <= n:
        picks = np.array(list(itertools.combinations(range(len(pool)), k)))
    else:
        picks = np.argsort(np.random.default_rng(seed).random((n, len(pool))), 1)[:, :k]
    mask = np.zeros((len(picks), len(pool)), bool)
    mask[np.arange(len(picks))[:, None], picks] = True
    diff = (mask @ pool) / k - (~mask @ pool) / (len(pool) - k)
    return float(np.mean(np.abs(diff) >= abs(a.mean() - b.mean()) - 1e-12))


def stat(values, scale=1.0):
    """(mean, CI low, CI high) of per-seed values, None values left out; None if empty."""
    x = np.array([v for v in values if v is not None], float) * scale
    return (float(x.mean()),) + bootstrap_ci(x) if len(x) else None


def atomic_write(path, write):
    """write(tmp), then rename tmp to path: nobody reads a half-written file."""
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    write(tmp)
    os.replace(tmp, path)


def write_table(out, name, header, rows, digits=1):
    """name.md and name.csv; a (mean, low, high) cell is "mean [low, high]" in Markdown
    and three columns in CSV. Returns the Markdown."""
    fmt = lambda v: ("–" if v is None or (isinstance(v, float) and np.isnan(v))
                     else f"{v:,.{digits}f}" if isinstance(v, float) else str(v))
    cell = lambda v: fmt(v[0]) + ("" if np.isnan(v[1]) else f" [{fmt(v[1])}, {fmt(v[2])}]") if isinstance(v, tuple) else fmt(v)
    md = "\n".join(["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
                   + ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]) + "\n"
    ci = [any(isinstance(r[i], tuple) for r in rows) for i in range(len(header))]
    table = [[x for h, c in zip(header, ci) for x in ([h, h + " CI low", h + " CI high"] if c else [h])]]
    spread = lambda v: list(v) if isinstance(v, tuple) else [v, None, None]   # a plain value: no interval
    table += [[x for v, c in zip(r, ci) for x in (spread(v) if c else [v])] for r in rows]

    def write_csv(p):
        with open(p, "w", newline="") as f:
            csv.writer(f).writerows(table)
    atomic_write(out / f"{name}.md", lambda p: p.write_text(md))
    atomic_write(out / f"{name}.csv", write_csv)
    return md


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def drawn_episode(ev):
    """The evaluation episode that Figures 14-16 draw: the first success, else the first."""
    return next((x for x in ev["episodes"] if x["success"]), ev["episodes"][0])


CURVE_COLUMNS = ["episode", "env_steps", "return", "success", "steps"]   # Figures 12 and 13; the study's table


def save_records(recs, out, policies=False):
    """out/runs: every run's record without its model, as much of it as the report reads,
    so that `ippo.py report --runs out/runs` rebuilds the same report and reproduce.sh
    counts these runs as finished: config, meta, evals.csv, unseen.json, eval.json with
    the path of the drawn episode only, and for the Env 3 ablation curve.csv in
    CURVE_COLUMNS. With policies, also out/policies/IPPO-envE: the seed-0 IPPO runs whole,
    model included (where runs hold the model). Each folder is written under a hidden name, then swapped in."""
    def swap_in(tmp, dest):
        old = dest.with_name(f".{dest.name}.old")
        if old.exists() and not dest.exists():   # an earlier swap cut off between its renames
            old.rename(dest)
        shutil.rmtree(old, ignore_errors=True)
        if dest.exists():
            dest.rename(old)
        tmp.rename(dest)
        shutil.rmtree(old, ignore_errors=True)
    dest = out / "runs"
    if recs and not any(r["dir"].parent.resolve() == dest.resolve() for r in recs):   # no runs: keep the old records
        tmp = Path(tempfile.mkdtemp(prefix=".runs.partial-", dir=out))
        for r in recs:
            d = tmp / r["dir"].name
            d.mkdir()
            for name in ("config.json", "evals.csv", "unseen.json", "meta.json"):
                if (r["dir"] / name).is_file():
                    shutil.copy2(r["dir"] / name, d / name)
            keep = drawn_episode(r["eval"])
            eps = [x if x is keep else {k: v for k, v in x.items() if k != "path"} for x in r["eval"]["episodes"]]
            write_json(d / "eval.json", dict(r["eval"], episodes=eps))
            if r["env"] == 3 and r["variant"] in ABLATION and (r["dir"] / "curve.csv").is_file():
                with open(r["dir"] / "curve.csv") as f, open(d / "curve.csv", "w", newline="") as g:
                    w = csv.DictWriter(g, CURVE_COLUMNS, extrasaction="ignore")
                    w.writeheader()
                    w.writerows(csv.DictReader(f))
        swap_in(tmp, dest)
    for r in recs if policies else []:
        if r["variant"] == "IPPO" and r["seed"] == 0 and (r["dir"] / "model.pt").is_file():
            tmp = Path(tempfile.mkdtemp(prefix=".policy.partial-", dir=out))
            shutil.copytree(r["dir"], tmp / "run")
            (out / "policies").mkdir(exist_ok=True)
            swap_in(tmp / "run", out / "policies" / f"IPPO-env{r['env']}")
            tmp.rmdir()


def save_figure(fig, out, name):
    """PNG and PDF, without a creation date, so that the same runs give the same files."""
    for ext, meta in (("png", {"Software": None}), ("pdf", {"CreationDate": None, "Producer": None})):
        atomic_write(out / f"{name}.{ext}", lambda p: fig.savefig(p, dpi=110, bbox_inches="tight", metadata=meta))
    pyplot().close(fig)


def draw_map(ax, m):
    """A map on a matplotlib 3D axis: obstacles, cross-map walls (red), start and goal."""
    b, ang = m.boxes, np.linspace(0, 2 * np.pi, 24)
    is_wall = np.isin(np.arange(len(b)), m.walls)
    for sel, colour in ((~is_wall, "#9aa5b1"), (is_wall, "#c0504d")):
        if sel.any():
            ax.bar3d(*b[sel, :3].T, *(b[sel, 3:] - b[sel, :3]).T, color=colour, alpha=0.5, edgecolor="none")
    for cx, cy, r, z0, z1 in m.cylinders:
        ax.plot_surface(cx + r * np.cos(ang)[None].repeat(2, 0), cy + r * np.sin(ang)[None].repeat(2, 0),
                        np.array([[z0], [z1]]).repeat(24, 1), color="#7f8c9a", alpha=0.6, linewidth=0)
    ax.scatter(*m.start, color="red", s=40)
    ax.scatter(*m.goal, color="red", marker="*", s=160)
    ax.set(xlim=(0, m.size[0]), ylim=(0, m.size[1]), zlim=(0, 10), xlabel="x (m)", ylabel="y (m)")
    ax.set_zlabel("z (m)", labelpad=-2)
    ax.set_zticks([0, 5, 10])
    ax.set_box_aspect((1, 1, 0.3), zoom=0.82)   # room for the z label inside the panel


def draw_path(ax, path, flight_z=0.2):
    """A path (k, 3): its ground segments green, its flight segments blue."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection
    p = np.asarray(path, float)
    fly = (p[:-1, 2] > flight_z) | (p[1:, 2] > flight_z)
    for sel, colour, label in ((~fly, "#2e8b57", "ground"), (fly, "#1f5fbf", "flight")):
        if sel.any():
            ax.add_collection3d(Line3DCollection([p[i:i + 2] for i in np.flatnonzero(sel)], colors=colour,
                                                 linewidths=2, label=label))
    ax.legend(fontsize=7, loc="upper left")


def draw_map_file(env_id, path, map_seed=None):
    """One map in 3D with its energy-optimal path (a paper map, or an unseen one)."""
    from env import make_map, plan_energy_optimal
    check_map_seed(map_seed, "map")
    check_output_file(path, "map", FIGURE_TYPES)
    m = make_map(env_id, map_seed)
    plan = plan_energy_optimal(m, 0.5)
    fig = pyplot().figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    draw_map(ax, m)
    draw_path(ax, plan["path"])
    ax.set_title(f"{m.name}: optimal {plan['energy_J'] / 1000:.2f} kJ, {plan['length']:.1f} m "
                 f"({plan['flight_length']:.1f} m flown)")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"wrote {path}")


def band(ax, curves, label, n=80):
    """Seed mean of curves [(env steps, y)] on a shared grid, and a band from the worst
    to the best seed."""
    curves = [(x, y) for x, y in curves if len(x) > 1]
    if curves:
        grid = np.linspace(max(x[0] for x, _ in curves), min(x[-1] for x, _ in curves), n)
        ys = np.array([np.interp(grid, x, y) for x, y in curves])
        line, = ax.plot(grid / 1e6, ys.mean(0), label=f"{label} ({len(curves)} seed{'s' * (len(curves) > 1)})")
        ax.fill_between(grid / 1e6, ys.min(0), ys.max(0), color=line.get_color(), alpha=0.15)


def check_report_out(out, runs=None, n_runs=None, force=False):
    """Fail before any work if out cannot hold a report: a file in its place, or no
    writable folder to make it in. With n_runs (the finished runs the report would read):
    fail on none, and on fewer than the report already in out has, unless force."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        fail(f"--out {out} is a file, not a folder for the report")
    base = next(a for a in [out, *out.parents] if a.exists())
    if not base.is_dir() or not os.access(base, os.W_OK):
        fail(f"--out {out}: cannot make a folder in {base}")
    if n_runs is None:
        return
    if n_runs == 0:
        fail(f"no finished run under {runs} (a typo in --runs?): nothing to report")
    have = sum(1 for _ in (out / "runs").glob("*/meta.json"))
    if n_runs < have and not force:
        fail(f"{out} holds a report of {have} runs and this one would have {n_runs} (from {runs}): pass --force to "
             "replace it, or choose another --out")


def report(runs, out, profile=None, seeds=None, force=False):
    """Every figure and table, and out/README.md with the manifest, from the finished
    runs under runs. A missing run leaves empty cells; no runs at all, or fewer than the
    report already in out was made from (unless force), is an error."""
    from env import EnvConfig, PAPER_MAPS, make_map, plan_energy_optimal
    plt, out, t0, commit = pyplot(), Path(out), time.time(), git_commit()   # the commit before writing
    recs, by, md = load_grid(runs), {}, {}
    check_report_out(out, runs, len(recs), force)
    out.mkdir(parents=True, exist_ok=True)
    for r in recs:
        by.setdefault((r["env"], r["variant"]), []).append(r)
    seeds_of = lambda e, v, f: [f(r) for r in by.get((e, v), [])]
    of = lambda e, v, key, scale=1.0: stat(seeds_of(e, v, lambda r: r["s"][key]), scale)
    maps = {e: make_map(e) for e in (1, 2, 3)}
    plans = {e: plan_energy_optimal(m, 0.5) for e, m in maps.items()}
    # Tables 1-3: the environment (env.py's constants and the maps), Table 2, Table 3
    c = EnvConfig()
    rows = [("map size (m)", " × ".join(f"{v:g}" for v in maps[1].size)),
            ("start, goal", f"{maps[1].start.tolist()}, {maps[1].goal.tolist()}"),
            ("ground: speed, energy", f"{c.v_ground} m/s, {c.c_ground} J/m"), ("flight: speed, energy", f"{c.v_air} m/s, {c.c_air} J/m"),
            ("flight mode above; a mode change freezes for", f"{c.flight_z} m; {c.freeze_s} s"),
            ("time step; episode limit; LiDAR", f"{c.dt} s; {c.max_steps} steps; 11 rays of {c.lidar_range} m")]
    for e, m in maps.items():
        rows += [(f"Env {e}: obstacles (cylinders, boxes)", f"{len(m.cylinders)}, {len(m.boxes) - len(m.walls)} (footprint "
                  f"{100 * m._footprint(0.1).mean():.1f} %, target {100 * PAPER_MAPS[e]['density']:.0f} %)"),
                 (f"Env {e}: cross-map walls", ", ".join(f"{h:g} m" for h in m.boxes[m.walls, 5]))]
    md["table1_environment"] = write_table(out, "table1_environment", ["quantity", "value"], rows)
    md["table2_hyperparameters"] = write_table(out, "table2_hyperparameters", ["name", "default", "from the paper?", "meaning"],
                                               [(n, repr(d), p or "no", h) for n, d, p, h in table2_rows()])
    md["table3_ablation_variants"] = write_table(out, "table3_ablation_variants", ["variant", "algorithm", "GRU", "OU", "ATTN"], [
        (v, f["algo"].upper()) + tuple("✓" if f[k] else "✗" for k in ("gru", "ou", "attn")) for v, f in VARIANTS.items()])
    # Table 4: paths and energy of the successful evaluation episodes; the optimum; the paper's
    rows = []
    for e in (1, 2, 3):
        p = plans[e]
        for v in COMPARISON:
            n_win = seeds_of(e, v, lambda r: r["s"]["success_mean_energy_J"] is not None)
            rows.append((e, v, len(n_win), sum(n_win)) + tuple(of(e, v, "success_mean_" + k) for k in (
                "path_length", "flight_length", "ground_length")) + (of(e, v, "success_mean_energy_J", 1e-3),
                of(e, v, "success_mean_energy_J", 1 / p["energy_J"])) + PAPER[(e, v)][:4])
        rows.append((e, "optimal planner", "–", "–", p["length"], p["flight_length"], p["ground_length"],
                     p["energy_J"] / 1000, 1.0, None, None, None, None))
    md["table4_paths_energy"] = write_table(out, "table4_paths_energy", [
        "env", "algorithm", "seeds", "seeds with a success", "path m", "flight m", "ground m", "energy kJ",
        "energy / optimal", "paper path m", "paper flight m", "paper ground m", "paper energy kJ"], rows, 2)
    # Table 5 and the ablation: reward and success, and the permutation test against IPPO
    def reward_rows(e, variants, paper):
        ippo = seeds_of(e, "IPPO", lambda r: r["s"]["success_rate"])
        return [(e, v, len(by.get((e, v), [])), of(e, v, "mean_return"), of(e, v, "success_rate", 100),
                 None if v == "IPPO" else permutation_p(ippo, seeds_of(e, v, lambda r: r["s"]["success_rate"])))
                + paper(v) for v in variants]
    md["table5_reward_success"] = write_table(out, "table5_reward_success", [
        "env", "algorithm", "seeds", "avg reward", "success %", "p (success = IPPO's)", "paper avg reward",
        "paper success %"], [r for e in (1, 2, 3) for r in reward_rows(e, COMPARISON, lambda v, e=e: PAPER[(e, v)][4:])], 2)
    md["ablation_env3"] = write_table(out, "ablation_env3", [
        "env", "variant", "seeds", "avg reward", "success %", "p (success = IPPO's)", "paper final reward ≈",
        "paper success % ≈"], reward_rows(3, ABLATION, lambda v: PAPER_ABLATION[v]), 2)
    # beyond the paper: smoothness, unseen maps, every run
    groups = sorted(by)
    md["smoothness"] = write_table(out, "smoothness", [
        "env", "algorithm", "seeds", "smoothness: mean ‖a_t − a_t−1‖²", "mode switches per episode"],
        [(e, v, len(by[(e, v)]), of(e, v, "mean_smoothness"), of(e, v, "mean_mode_switches")) for e, v in groups], 3)
    unseen = lambda key, scale: lambda r: np.mean([u["summary"][key] or 0 for u in r["unseen"]]) * scale if r["unseen"] else None
    md["unseen_maps"] = write_table(out, "unseen_maps", [
        "env", "algorithm", "seeds", "unseen maps", "success % (paper map)", "success % (unseen maps)", "energy kJ (unseen maps)"],
        [(e, v, len(by[(e, v)]), len(by[(e, v)][0]["unseen"]), of(e, v, "success_rate", 100),
          stat(seeds_of(e, v, unseen("success_rate", 100))), stat(seeds_of(e, v, unseen("mean_energy_J", 1e-3))))
         for e, v in groups])
    md["runs"] = write_table(out, "runs", ["run", "env steps", "episodes", "wall time s", "success %", "avg reward",
                                           "energy kJ", "best success % during training", "at env steps"], [
        (r["dir"].name, r["meta"]["env_steps"], r["meta"]["episodes"], r["meta"]["wall_time_s"], 100 * r["s"]["success_rate"],
         r["s"]["mean_return"], r["s"]["mean_energy_J"] / 1000) + best_evaluation(r["evals"]) for r in recs])
    # Figure 11: the maps
    fig = plt.figure(figsize=(15, 5))
    for e, m in maps.items():
        draw_map(fig.add_subplot(1, 3, e, projection="3d", title=f"Env {e}"), m)
    save_figure(fig, out, "fig11_maps")
    # Figures 12 and 13: the ablation's learning curves on Env 3, against env steps
    fig12, ax12 = plt.subplots(figsize=(7, 4.5))
    fig13, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(13, 4.5))
    block = lambda c, key: c[key][:len(c[key]) // 100 * 100].reshape(-1, 100)   # blocks of 100 episodes
    for v in ABLATION:
        curves = [read_table(r["dir"] / "curve.csv") for r in by.get((3, v), []) if (r["dir"] / "curve.csv").is_file()]
        w = [max(1, min(100, len(c["return"]))) for c in curves]
        band(ax12, [(c["env_steps"][k - 1:], np.convolve(c["return"], np.ones(k) / k, "valid")) for c, k in zip(curves, w)], v)
        band(ax_a, [(block(c, "env_steps")[:, -1], block(c, "success").mean(1)) for c in curves], v)
        band(ax_b, [(r["evals"]["env_steps"], r["evals"]["success_rate"]) for r in by.get((3, v), []) if r["evals"]], v)
    n_eval = sorted({r["cfg"]["eval_episodes"] for r in recs}) or [Config.eval_episodes]
    ax12.set(xlabel="env steps (millions)", ylabel="return per training episode (mean of 100)", title="Fig. 12: ablation on Env 3")
    ax_a.set(title="Fig. 13, the paper's measure (training episodes, some with an exploring start)",
             ylabel="success per 100 episodes", xlabel="env steps (millions)")
    ax_b.set(title="Fig. 13, the evaluation from the fixed start", xlabel="env steps (millions)",
             ylabel=f"success, {' or '.join(map(str, n_eval))} deterministic episodes")
    for ax, needs in ((ax12, "101 training episodes"), (ax_a, "200 training episodes"), (ax_b, "two evaluations")):
        if ax.lines:
            ax.legend(fontsize=8)
        else:   # e.g. the smoke profile's runs are too short
            ax.text(0.5, 0.5, f"no curve: no Env 3 ablation run\nwith {needs} yet", ha="center", va="center",
                    transform=ax.transAxes, color="grey")
    save_figure(fig12, out, "fig12_ablation_reward")
    save_figure(fig13, out, "fig13_ablation_success")
    # Figures 14-16: paths of IPPO, PPO, DDPG (lowest seed, its first successful episode), and the optimum
    for e, name in zip((1, 2, 3), FIGURES[3:6]):
        fig = plt.figure(figsize=(20, 5.5))
        for i, v in enumerate(["IPPO", "PPO", "DDPG", "optimal planner"]):
            ax = fig.add_subplot(1, 4, i + 1, projection="3d", title=f"{v}: no run yet")
            draw_map(ax, maps[e])
            if v == "optimal planner":
                ep, where = dict(plans[e], success=1), "from the fixed start"
            elif by.get((e, v)):
                r = min(by[(e, v)], key=lambda r: r["seed"])
                ep, where = drawn_episode(r["eval"]), f"seed {r['seed']}"
            else:
                continue
            draw_path(ax, ep["path"])
            ax.set_title(f"{v} ({where}): {'reached the goal' if ep['success'] else 'failed'}\n"
                         f"{ep['energy_J'] / 1000:.2f} kJ, {ep['flight_length']:.1f} m flown", fontsize=9)
        save_figure(fig, out, name)
    # Figure 17: Table 5 as bars, ours with the bootstrap interval, the paper's hatched
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    for ax, key, scale, k, label in ((axes[0], "mean_return", 1, 4, "avg reward"), (axes[1], "success_rate", 100, 5, "success %")):
        for j, v in enumerate(COMPARISON):
            m, lo, hi = np.array([of(e, v, key, scale) or (np.nan,) * 3 for e in (1, 2, 3)]).T
            x = np.arange(3) + (j - 1) * 0.27
            bar = ax.bar(x - 0.065, m, 0.13, yerr=np.nan_to_num(np.abs([m - lo, hi - m])), label=f"{v} (kit)", capsize=2)
            ax.bar(x + 0.065, [PAPER[(e, v)][k] for e in (1, 2, 3)], 0.13, color=bar[0].get_facecolor(), alpha=0.45,
                   hatch="//", label=f"{v} (paper)")
        ax.set(xticks=range(3), xticklabels=["Env 1", "Env 2", "Env 3"], ylabel=label, title=f"Fig. 17: {label}")
        ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    save_figure(fig, out, "fig17_reward_success")
    save_records(recs, out, policies=profile == "paper")
    write_report_readme(out, recs, md, profile, seeds, runs, time.time() - t0, commit)
    print(f"report: {len(recs)} runs -> {out}/README.md, {len(FIGURES)} figures (PNG, PDF), {len(TABLES)} tables (MD, CSV)")


def write_report_readme(out, recs, md, profile, seeds, runs, report_s, commit):
    """out/README.md: the manifest of the runs (and the runs still missing), then every
    figure and table."""
    metas = [r["meta"] for r in recs]
    expected = [name for name, _ in grid(profile, seeds)] if profile in PROFILES else []
    missing = sorted(set(expected) - {r["dir"].name for r in recs})
    starts = [time.mktime(time.strptime(m["started"], "%Y-%m-%d %H:%M:%S")) for m in metas]
    span = max(s + m["wall_time_s"] for s, m in zip(starts, metas)) - min(starts) if metas else 0
    m0 = metas[0] if metas else dict(versions(), hostname=socket.gethostname(), platform=platform.platform())
    manifest = [
        ("profile; runs folder", f"{profile}; {runs}"), ("finished runs", f"{len(recs)} of {len(expected) or len(recs)}"),
        ("seeds", ", ".join(str(s) for s in sorted({r["seed"] for r in recs})) or "–"),
        ("budget per run", "; ".join(f"{s:,} env steps" for s in sorted({r["cfg"]["steps"] for r in recs})) or "–"),
        ("commits of the runs; of the report", ", ".join(sorted({str(m["git_commit"]) for m in metas})) + f"; {commit}"),
        ("versions", ", ".join(f"{k} {m0[k]}" for k in ("python", "numpy", "torch", "matplotlib", "tqdm"))),
        ("machine", f"{m0['hostname']}, {os.cpu_count()} cores, {m0['platform']}, CPU kernels "
                    f"{', '.join(sorted({str(m.get('cpu_capability', 'not recorded')) for m in metas}) or ['–'])}"),
        ("wall time", f"training {sum(m['wall_time_s'] for m in metas) / 3600:.2f} h in all, {span / 3600:.2f} h from the "
                      f"first start to the last end; this report {report_s:.0f} s")]
    text = ["# Results: the paper's figures and tables, regenerated by the kit", "",
            "Written by `python ippo.py report` (the last step of `bash reproduce.sh`) from the run records alone. "
            "A cell is the mean over seeds with the 95 % bootstrap interval across seeds in brackets (none with one "
            "seed); `p` is a two-sided permutation test of the per-seed success rates against IPPO's. The paper's "
            "values stand beside ours; the kit's rewards are on another scale (the goal alone pays 800).", "",
            "## Manifest", "", "| | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in manifest] + [""]
    if missing:
        text += [f"Not finished yet ({len(missing)}): {', '.join(missing)}. `bash reproduce.sh` resumes the grid.", ""]
    likelihoods = {}   # PPO runs with OU noise trained with another likelihood than today's default
    for r in recs:
        lik = recorded_config(r["cfg"]).ou_likelihood
        if r["cfg"]["algo"] == "ppo" and r["cfg"]["ou"] and lik != Config.ou_likelihood:
            likelihoods.setdefault(lik, []).append(r["dir"].name)
    for lik, names in likelihoods.items():
        text += [f"**{len(names)} runs with OU noise were trained with the `{lik}` OU likelihood**, not today's "
                 f"default `{Config.ou_likelihood}`; their policy gradient was biased (the learning study's section 15, "
                 f"`results/study/README.md`, measures the difference): {', '.join(sorted(names))}.", ""]
    for name, title in REPORT:
        text += [f"## {title}", "", f"![{name}]({name}.png)" if name in FIGURES else md[name] + f"\n(`{name}.csv`)", ""]
    text += [f"- `{d}/`: {what}" for d, what in (
        ("runs", "the run records behind every number here, without the models (config, meta, evaluation with the "
                 "drawn path only, evals.csv, unseen maps; the Env 3 ablation's curve.csv): `python ippo.py report --runs "
                 f"{out}/runs --out DIR` rebuilds this report from them"),
        ("policies", "IPPO's seed-0 runs with their models: `python ippo.py eval --run results/policies/IPPO-env1`"),
        ("study", "the learning study, its report (`study/README.md`) and records")) if (out / d).is_dir()]
    atomic_write(out / "README.md", lambda p: p.write_text("\n".join(text)))


# --------------------------------------------------------------------------------------
# The command line: every Config field is a flag of `train`, with its help line.
# --------------------------------------------------------------------------------------
class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block)."""

    def error(self, message):
        raise SystemExit(f"{self.prog}: error: {message} (see --help)")


def positive_int(s):
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {s!r}")
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def add_config_flags(p):
    """One flag per Config field; default None, so the flags given explicitly are known."""
    for f in fields(Config):
        source = f.metadata["paper"]
        origin = ("; paper: " + source if source else "; not from the paper") if f.metadata["table2"] else ""
        valid = f"; {VALID[f.name]}" if f.name in VALID else ""
        help = f"{f.metadata['help']} [default {f.default!r}{valid}{origin}]".replace("%", "%%")   # argparse formats %
        if f.type in (bool, "bool"):
            p.add_argument(flag(f.name), action=argparse.BooleanOptionalAction, default=None, help=help)
        else:
            kind = {"int": int, "float": float, "str": str}.get(f.type, f.type) if isinstance(f.type, str) else f.type
            ch = [c for c in (f.metadata["choices"] or ()) if c not in ("", "custom")] or None
            p.add_argument(flag(f.name), type=kind, default=None, choices=ch, help=help,
                           metavar=None if ch else f.name.upper())


def config_from_args(args):
    given = {f.name: getattr(args, f.name) for f in fields(Config) if getattr(args, f.name) is not None}
    if given.get("variant"):
        for k, v in VARIANTS[given["variant"]].items():
            if k in given and given[k] != v and not (k == "ou" and given.get("algo") == "ddpg"):
                fail(f"--variant {given['variant']} sets {k}={v}, which conflicts with the {k} flag given")
            given[k] = v
    if given.get("algo") == "ddpg":
        given["ou"] = True   # DDPG explores with OU noise (the original DDPG choice)
    if ("steps" in given or "seconds" in given) and "episodes" not in given:
        given["episodes"] = NO_EPISODE_BUDGET   # asked for steps or seconds: they end the run, not 4,100 episodes
    return Config(**given)


NO_EPISODE_BUDGET = 10 ** 9


def budget_text(cfg):
    """The budgets that can end a run, in words."""
    parts = ([f"{cfg.episodes:,} episodes"] if cfg.episodes < NO_EPISODE_BUDGET else []) + [f"{cfg.steps:,} env steps"]
    parts += [f"{cfg.seconds:g} s"] if cfg.seconds else []
    return "budget: " + (parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]
                         + ", whichever ends first")


def build_parser():
    p = Parser(prog="ippo.py", description=__doc__.split("\n\n")[0],
               formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND", parser_class=Parser)
    t = sub.add_parser("train", help="train one run and write its run record", description="Train one run (PPO with "
                       "the --gru, --ou and --attn flags, or DDPG) and write its run record to --out. Every "
                       "hyper-parameter is a flag; the help of each says its default, its range and its source.")
    add_config_flags(t)
    t.add_argument("--out", required=True, help="run directory to create (must not exist yet)")
    e = sub.add_parser("eval", help="re-evaluate a saved run; prints the critic's value of the start states, then the summary line",
                       description="Re-evaluate a run record (25 deterministic episodes from the jittered fixed start; "
                       "--map-seed K: on the unseen map K of the same class), say whether it matches the stored "
                       "eval.json, print the critic's value of the start states and, last, the summary line.")
    e.add_argument("--run", required=True, help="run directory written by train")
    e.add_argument("--map-seed", type=int, default=None, help="evaluate on the unseen map make_map(env, seed=K)")
    e.add_argument("--episodes", type=positive_int, default=None, help="evaluation episodes (default: the run's, 25)")
    e.add_argument("--save", default=None, help="also write this evaluation to a JSON file")
    j = sub.add_parser("jobs", help="print one train command per run of a profile's grid not finished yet",
                       description="Print one `ippo.py train` command per run of the profile's grid not finished yet "
                       "under --runs, and on stderr the plan with a time estimate from this machine's speed.")
    r = sub.add_parser("report", help="Figures 11-17, Tables 1-5 and README.md from the finished runs",
                       description="Write Figures 11-17, Tables 1-5 and README.md (with the manifest of the runs) to "
                       "--out from the finished runs under --runs; the run records go to OUT/runs.")
    for q in (j, r):
        q.add_argument("--profile", choices=list(PROFILES), default="paper", help="grid profile [default paper]")
        q.add_argument("--seeds", type=positive_int, default=None, help="seeds 0..K-1 [default: the profile's]")
        q.add_argument("--runs", default=None, help="run folder [default runs/PROFILE]")
    j.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, help="parallel jobs (for the estimate)")
    j.add_argument("--all", action="store_true", help="also the finished runs (e.g. for a cluster's job array)")
    j.add_argument("--out", default=None, help="the report folder to come: checked now, before any training")
    j.add_argument("--no-measure", action="store_true", help="estimate from the reference speeds, without a bench here")
    w = sub.add_parser("watch", help="while a grid trains, a line on its progress every minute (reproduce.sh runs it)",
                       description="Until every run of TODO (the commands of `ippo.py jobs`) has finished, print one "
                       "line every --every seconds: runs finished and training, env steps, time elapsed and to go.")
    w.add_argument("--todo", required=True, help="the file of `ippo.py jobs` commands")
    w.add_argument("--every", type=float, default=60.0, help="seconds between lines [default 60]")
    r.add_argument("--out", default=None, help="report folder [default RUNS/report; results (paper) and results/quick "
                   "are the committed reports]")
    r.add_argument("--force", action="store_true", help="replace a report in --out made from more runs")
    mp = sub.add_parser("map", help="draw map N (1, 2 or 3) in 3D with its energy-optimal path to FILE",
                        description="Draw map N (1, 2 or 3; --map-seed K: an unseen map of that class) in 3D with its "
                        "energy-optimal path to FILE (.png, .pdf or .svg).")
    mp.add_argument("n", type=int, choices=(1, 2, 3), help="map")
    mp.add_argument("file", help="figure file (PNG or PDF)")
    mp.add_argument("--map-seed", type=int, default=None, help="an unseen map of that class")
    b = sub.add_parser("bench", help="training env-steps per second of every variant on Env 3",
                       description="Train each variant for --seconds on Env 3 (16 envs, no evaluation) and print its "
                       "env-steps per second, rollouts and updates together.")
    b.add_argument("--seconds", type=float, default=4.0, help="seconds of training per variant")
    b.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    b.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS), help="variants to time")
    return p


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.cmd is None:
        names = [a for a in parser._subparsers._group_actions[0].choices]
        fail(f"choose a command: {', '.join(names)} (`python ippo.py COMMAND --help` says more)")
    if args.cmd == "train":
        r = train(config_from_args(args), out=args.out, announce=True)
        print(summary_line(asdict(r["cfg"]), r["eval"]))
    elif args.cmd == "eval":
        eval_run(args.run, args.map_seed, args.episodes, args.save)
    elif args.cmd in ("jobs", "report"):
        runs = args.runs or f"runs/{args.profile}"
        if args.cmd == "jobs":
            if args.out:
                check_report_out(args.out)
            try:
                for line in job_lines(args.profile, args.seeds, runs, args.jobs, args.all, not args.no_measure):
                    print(line, flush=True)
            except BrokenPipeError:   # the reader stopped early (`ippo.py jobs | head`): not an error
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        else:
            report(runs, args.out or Path(runs) / "report", args.profile, args.seeds, args.force)
    elif args.cmd == "map":
        draw_map_file(args.n, args.file, args.map_seed)
    elif args.cmd == "watch":
        watch(args.todo, args.every)
    else:
        bench(args.seconds, args.variants, threads=args.threads)


if __name__ == "__main__":
    main()
