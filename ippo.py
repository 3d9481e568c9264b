"""ippo.py: the trainer of Jiang, Liu, Wang, Wang, "Global Path Planning for Land-Air
Amphibious Biomimetic Robot Based on Improved PPO" (Biomimetics 2026, 11(1), 25).

One PPO implementation with the paper's three improvements as flags (--gru: the Fig. 7 policy,
§4.2; --ou: Ornstein-Uhlenbeck exploration, §4.3; --attn: the Fig. 10 value network, §4.4), and
DDPG, the §5.3 baseline, as a second short training function. Read top to bottom: Tables 2 and
3 (Config, VARIANTS); the networks; the OU process; PPO (rollout, GAE, Eq. 4-7); DDPG; training
and evaluating a run (make_env, with the env interface; RunLog, evaluate, train, train_together:
seeds in one process); the command line. Records, checks and flags are runs.py's.

    python ippo.py train --variant IPPO --env 3 --seed 0 --out runs/ippo-env3-s0
    python ippo.py train --algo ppo --gru --ou --env 1 --episodes 500 --out runs/x
    python ippo.py eval --run runs/ippo-env3-s0 [--map-seed 7] [--episodes 25]
"""

import copy
import csv
import json
import math
import os
import platform
import shutil
import socket
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch
import torch.nn as nn
from tqdm import tqdm

HERE = Path(__file__).resolve().parent
LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0  # the clamp of the policy's log std


# == Table 2 (§5.1) and Table 3 (§5.2): the hyper-parameters and the variants ============
def hp(default, help, paper=None, choices=None, valid=None, table2=True):
    """A field of Config: default, --help line, source in the paper (None: ours), choices, valid:
    a range check_config checks, --help states (">= 1"; "(0, 1]", round brackets open; finite)."""
    meta = dict(help=help, paper=paper, choices=choices, valid=valid, table2=table2)
    return field(default=default, metadata=meta)


def run_arg(default, help, choices=None, valid=None):
    """A choice of run (what to train, where, on which machine), not a Table 2 row."""
    return hp(default, help, None, choices, valid, table2=False)


ppo_flags = lambda gru=False, ou=False, attn=False: dict(
    algo="ppo", gru=gru, ou=ou, attn=attn, twin_q=False
)
VARIANTS = {  # Table 3 and the §5.3 baseline by their flags (experiments/profiles.py: maps)
    "PPO": ppo_flags(),
    "PPO_ATTEN": ppo_flags(attn=True),
    "PPO_OU": ppo_flags(ou=True),
    "PPO_GRU": ppo_flags(gru=True),
    "IPPO": ppo_flags(True, True, True),
    "DDPG": dict(algo="ddpg", gru=False, ou=True, attn=False, twin_q=False),
    "DDPG_TWIN": dict(algo="ddpg", gru=False, ou=True, attn=False, twin_q=True),
}  # beyond the paper: TD3's two critics


@dataclass
class Config:
    """Table 2's hyper-parameters and the run's choices, each a flag of `ippo.py train`."""

    # -- what to train ----------------------------------------------------------------
    algo: str = run_arg(
        "ppo",
        "ppo (with the flags below) or ddpg (§5.3)",
        choices=("ppo", "ddpg"),
    )
    gru: bool = run_arg(False, "policy with a GRU (Fig. 7, §4.2), trained as recurrent PPO")
    ou: bool = run_arg(False, "Ornstein-Uhlenbeck noise (§4.3, Eq. 25-26); DDPG always has it")
    attn: bool = run_arg(False, "value network with multi-head self-attention (Fig. 10, §4.4)")
    twin_q: bool = run_arg(False, "DDPG: two Q critics, the target the smaller (TD3's)")
    variant: str = run_arg(
        "", "Table 3 shorthand: sets algo, gru, ou, attn, twin_q", choices=("", *VARIANTS, "custom")
    )
    env: int = run_arg(3, "environment: map 1, 2 or 3 of Fig. 11", choices=(1, 2, 3))
    seed: int = run_arg(
        0, "one seed for torch, numpy, the env, the OU noise and replay sampling", valid=">= 0"
    )
    # -- budget: whichever of episodes, steps and seconds ends first ------------------
    episodes: int = hp(
        4100, "training episodes (Table 2 'training rounds')", paper="Table 2", valid=">= 1"
    )
    steps: int = run_arg(
        50_000_000, "env-step cap (a large cap: the paper budgets episodes only)", valid=">= 1"
    )
    seconds: float = run_arg(0.0, "wall-clock cap in seconds, 0 = none (bench)", valid=">= 0")
    # -- environment: env.py's task settings (README, "Deviations from the paper") ---------
    task: str = run_arg(
        "learnable", "learnable (the kit's deviations) or paper", choices=("learnable", "paper")
    )
    max_steps: int = hp(
        800, "steps per episode, then truncation (bootstrapped)", paper="Table 2", valid=">= 1"
    )
    env_kwargs: str = run_arg(
        "", "env settings over the task's as JSON, e.g. '{\"sigma_over\": 0.5}' (EnvConfig)"
    )
    maps: str = run_arg(
        "", "train on maps of the class: K (the first K training maps) or fresh (new each episode)"
    )
    guide: str = run_arg(
        "", "residual: correct the scripted controller (beyond the paper)", choices=("", "residual")
    )
    # -- PPO (§3, Eq. 4-7) ---------------------------------------------------------------
    gamma: float = hp(
        0.995, "discount factor (also the env's shaping discount)", paper="Table 2", valid="(0, 1]"
    )
    gae_lambda: float = hp(0.95, "GAE factor lambda", paper="Table 2", valid="[0, 1]")
    lr: float = hp(
        2.5e-4, "Adam learning rate (PPO; DDPG actor and critic)", paper="Table 2", valid="> 0"
    )
    clip_eps: float = hp(0.2, "clipping range epsilon of Eq. 5", paper="Table 2", valid="(0, 1)")
    minibatch: int = hp(
        256, "minibatch in transitions (PPO, DDPG)", paper="Table 2 'batch size'", valid=">= 1"
    )
    num_envs: int = hp(16, "parallel environments", valid=">= 1")
    rollout: int = hp(
        128, "rollout steps per env between PPO updates (16 x 128 = 2048 transitions)", valid=">= 1"
    )
    epochs: int = hp(4, "PPO epochs over each rollout", valid=">= 1")
    vf_coef: float = hp(0.5, "c1 of Eq. 7, weight of the value loss", valid=">= 0")
    ent_coef: float = hp(0.001, "c2 of Eq. 7, weight of the entropy bonus", valid=">= 0")
    max_grad_norm: float = hp(0.5, "global gradient-norm clip", valid="> 0")
    norm_adv: bool = hp(True, "normalise advantages per minibatch")
    anneal_lr: bool = hp(
        False, "anneal the learning rate linearly to 0 over the budget that ends first"
    )
    reward_scale: float = hp(
        0.01, "fixed factor on rewards for critics and advantages (no running stats)", valid="> 0"
    )
    # -- networks (Fig. 7 and Fig. 10) -------------------------------------------------
    hidden: int = hp(
        128, "width of the feature layer and the GRU (MLP critics: 2)", paper="Fig. 7", valid=">= 1"
    )
    head: int = hp(64, "width of the mean and std heads", paper="Fig. 7", valid=">= 1")
    std_head: bool = hp(
        True, "state-dependent std head (Fig. 7), else a state-independent log std", paper="Fig. 7"
    )
    log_std_init: float = hp(
        -1.0,
        "initial log std of the Gaussian policy (std 0.37; the study's section 9)",
        valid=f"[{LOG_STD_MIN:g}, {LOG_STD_MAX:g}]",
    )
    chunk: int = hp(
        16, "GRU: sequence length replayed in the update (divides rollout)", valid=">= 1"
    )
    attn_heads: int = hp(2, "attention heads h of Eq. 27-30", valid=">= 1")
    attn_dim: int = hp(32, "token embedding width D (each head uses D / h)", valid=">= 1")
    attn_tokens: str = hp(
        "groups",
        "tokens: groups (position, velocity, goal, each ray; env.obs_layout) or scalars (one per "
        "input)",
        choices=("groups", "scalars"),
    )
    # -- OU process (§4.3, Eq. 25-26) --------------------------------------------------
    ou_theta: float = hp(
        0.5,
        "PPO: OU mean reversion theta (lag-1 autocorrelation 1 - theta dt; the study's section 5: "
        "0.15 fails on Env 3)",
        valid="> 0",
    )
    ou_sigma: float = hp(
        0.2, "OU volatility sigma (PPO rescales to unit variance: DDPG's only)", valid="> 0"
    )
    ou_dt: float = hp(1.0, "OU time step (one env step)", valid="> 0")
    ou_likelihood: str = hp(
        "recomputed",
        "PPO's law of a_t under OU noise, given the last draw: recomputed by the "
        "networks being updated (exact), stored while acting or marginal N(mean, std) (biased)",
        choices=("recomputed", "stored", "marginal"),
    )
    # -- DDPG (§5.3) -------------------------------------------------------------------
    ddpg_hidden: int = hp(
        128, "DDPG: width of the two hidden layers of actor and critic (as PPO's)", valid=">= 1"
    )
    buffer_size: int = hp(1_000_000, "DDPG: replay buffer capacity in transitions", valid=">= 1")
    tau: float = hp(0.005, "DDPG: soft target update rate", valid="(0, 1]")
    ddpg_ou_theta: float = hp(
        0.15, "DDPG: theta of its additive OU noise (the original DDPG value)", valid="> 0"
    )
    learning_starts: int = hp(
        10_000, "DDPG: env steps of uniform random actions before learning", valid=">= 0"
    )
    updates_per_step: int = hp(
        2,
        "DDPG: gradient steps per vector step (study §8: 4 no better, 45 % slower)",
        valid=">= 1",
    )
    # -- evaluation (25 deterministic episodes from the fixed start) and the machine ----
    eval_episodes: int = hp(
        25, "evaluation episodes (the paper's 25 independent runs)", paper="§5.3", valid=">= 1"
    )
    eval_seed: int = hp(
        2026, "evaluation seed, the same for every algorithm and training seed", valid=">= 0"
    )
    eval_jitter: float = hp(1.5, "evaluation start and goal jitter on the ground, m", valid=">= 0")
    planner_resolution: float = run_arg(
        0.5, "the lattice, m, of each final evaluation episode's optimum (0: none)", valid=">= 0"
    )
    eval_every: int = run_arg(
        0, "also evaluate every this many env steps (evals.csv), 0: never", valid=">= 0"
    )
    select_seed: int = run_arg(
        0, "with --eval-every: keep the best policy on the paper map, this seed", valid=">= 0"
    )
    unseen_maps: int = run_arg(
        0, "after training, also evaluate on unseen maps 1..K (unseen.json)", valid=">= 0"
    )
    heldout_maps: int = run_arg(
        0, "one episode on each of the first M --heldout maps, every evaluation", valid=">= 0"
    )
    heldout: str = run_arg(
        "validation", "validation (choose on) or test (report)", choices=("validation", "test")
    )
    threads: int = run_arg(1, "torch threads (1: parallel runs share the cores)", valid=">= 1")
    device: str = run_arg("cpu", "torch device", choices=("cpu", "cuda"))
    progress: bool = run_arg(True, "show a tqdm bar")


# == §3, §4.2 and §4.4: the networks =====================================================
# Actor: the Fig. 7 policy (or its feed-forward twin); critic: an MLP, or the Fig. 10 attention
# value network.
def layer_init(layer, std=math.sqrt(2), bias=0.0):  # noqa: B008 (a float, computed once)
    """Orthogonal weights and constant bias (the PPO implementation detail; not from the paper)."""
    nn.init.orthogonal_(layer.weight, std)
    if layer.bias is not None:
        nn.init.constant_(layer.bias, bias)
    return layer


def mlp(n_in, width, n_out, out_gain):
    """FC width + ReLU, FC width + ReLU, FC n_out: the MLP critic, and DDPG's actor and critic."""
    return nn.Sequential(
        layer_init(nn.Linear(n_in, width)),
        nn.ReLU(),
        layer_init(nn.Linear(width, width)),
        nn.ReLU(),
        layer_init(nn.Linear(width, n_out), out_gain),
    )


class GRUCell(nn.Module):
    """The GRU of Fig. 6, written as Eq. 21-24 (the original GRU, with the reset gate
    applied to h before the candidate's weights; torch.nn.GRUCell applies it after).
    [h, x] @ W is split into x @ W_x + h @ W_h so that the x parts of a whole sequence
    are computed in one matrix product (x_part) before the time loop. The state is h itself."""

    def __init__(self, n_in, n_h):
        super().__init__()
        self.state_size = n_h
        self.x_part = layer_init(
            nn.Linear(n_in, 3 * n_h), 1.0
        )  # W_r, W_z, W_h~ on x_t; b_r, b_z, b_h
        self.h_rz = layer_init(nn.Linear(n_h, 2 * n_h, bias=False), 1.0)  # W_r, W_z on h_{t-1}
        self.h_cand = layer_init(nn.Linear(n_h, n_h, bias=False), 1.0)  # W_h~ on r_t * h_{t-1}

    def forward(self, xw, h):
        """One step from xw = x_part(x_t) and the state h_{t-1}; returns the output and the
        state, h_t both."""
        xr, xz, xh = xw.chunk(3, -1)
        hr, hz = self.h_rz(h).chunk(2, -1)
        r = torch.sigmoid(xr + hr)  # Eq. 21
        z = torch.sigmoid(xz + hz)  # Eq. 22
        h_cand = torch.tanh(xh + self.h_cand(r * h))  # Eq. 23
        h = z * h_cand + (1 - z) * h  # Eq. 24
        return h, h


class Actor(nn.Module):
    """The Gaussian policy. With gru (Fig. 7): FC 128 + ReLU -> GRU 128 -> two heads of 64
    (FC 64 + ReLU + FC act_dim) for the mean and the log std. Without gru: the same with the GRU
    replaced by FC 128 + ReLU, so the ablation changes only the memory. std = exp(clamped log std);
    with std_head=False a state-independent parameter. The recurrent state is one (B, state_size)
    tensor, shaped here: the rollout stores it and the update replays from it without
    knowing what it holds."""

    def __init__(self, obs_dim, act_dim, cfg):
        super().__init__()
        H, F = cfg.hidden, cfg.head
        self.gru, self.std_from_head, self.state_size = (
            cfg.gru,
            cfg.std_head,
            0,
        )  # feed-forward: no state
        self.features = nn.Sequential(layer_init(nn.Linear(obs_dim, H)), nn.ReLU())
        if self.gru:
            self.cell = GRUCell(H, H)
            self.state_size = self.cell.state_size
        else:
            self.mid = nn.Sequential(layer_init(nn.Linear(H, H)), nn.ReLU())
        self.mean_head = nn.Sequential(
            layer_init(nn.Linear(H, F)), nn.ReLU(), layer_init(nn.Linear(F, act_dim), 0.01)
        )
        if self.std_from_head:
            self.std_head = nn.Sequential(
                layer_init(nn.Linear(H, F)),
                nn.ReLU(),
                layer_init(nn.Linear(F, act_dim), 0.01, cfg.log_std_init),
            )
        else:
            self.log_std = nn.Parameter(torch.full((act_dim,), cfg.log_std_init))

    @staticmethod
    def reset_state(state, start):
        """The recurrent state with the rows where an episode begins (start 1.0) zeroed: the
        one rule that acting (PPOAgent.rollout) and replay (forward_sequence) share."""
        return state * (1.0 - start).unsqueeze(-1)

    def heads(self, y):
        mean = self.mean_head(y)
        log_std = self.std_head(y) if self.std_from_head else self.log_std.expand_as(mean)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()

    def forward(self, obs, state=None):
        """One time step: obs (B, obs_dim), state (B, state_size), already reset where an
        episode begins -> mean, std (B, act_dim), the new state."""
        y = self.features(obs)
        if self.gru:
            y, state = self.cell(self.cell.x_part(y), state)
        else:
            y = self.mid(y)
        return (*self.heads(y), state)

    def forward_sequence(self, obs, state0, starts):
        """Replay stored sequences (time-major): obs (L, B, obs_dim), state0 (B, state_size) the
        state stored at each sequence's first step, starts (L, B) 1.0 where an episode begins.
        Returns mean, std (L, B, act_dim)."""
        xw = self.cell.x_part(self.features(obs))  # all steps at once
        state, out = state0, []
        for t in range(obs.shape[0]):
            y, state = self.cell(xw[t], self.reset_state(state, starts[t]))
            out.append(y)
        return self.heads(torch.stack(out))


def token_groups(layout, kind):
    """Which observation entries form each attention token, from the env's layout (obs_layout:
    [(part, numbers)] in order). "groups": each part one token, but each LiDAR ray one (env.py:
    position, velocity, goal (dx, dy, dz, D), 11 rays: 14 tokens; with the learnable task's
    goal-local offset a 15th); "scalars": one token per number."""
    groups, i = [], 0
    for part, n in layout:
        groups += (
            [[i + k] for k in range(n)]
            if part == "lidar" or kind == "scalars"
            else [list(range(i, i + n))]
        )
        i += n
    return groups


class Critic(nn.Module):
    """V(s). MLP: FC hidden + ReLU, FC hidden + ReLU, FC 1. With attn (Fig. 10): each token's
    features through its own linear map + ReLU (the MLP embedding), multi-head self-attention
    written out as Eq. 27-30 with a residual connection (not in the paper), then FC head + ReLU on
    the concatenated tokens and FC 1. Nothing mixes samples, so a batch gives the same values as one
    sample at a time."""

    def __init__(self, obs_dim, cfg, layout=None):
        super().__init__()
        H, F, self.attn = cfg.hidden, cfg.head, cfg.attn
        if not self.attn:
            self.net = mlp(obs_dim, H, 1, 1.0)
            return
        if (
            layout is None
            and cfg.attn_tokens == "groups"
            or layout
            and sum(n for _, n in layout) != obs_dim
        ):
            raise ValueError(
                "--attn-tokens groups needs the env's obs_layout, its parts adding up to its "
                f"{obs_dim} inputs (got {layout}); --attn-tokens scalars makes each number a token"
            )
        groups = token_groups(layout or [("inputs", obs_dim)], cfg.attn_tokens)
        self.n_tok, D = len(groups), cfg.attn_dim
        self.h, self.dk = cfg.attn_heads, D // cfg.attn_heads
        mask = torch.zeros(obs_dim, self.n_tok * D)  # token i sees only its own features
        for i, g in enumerate(groups):
            mask[g, i * D : (i + 1) * D] = 1.0
        self.register_buffer("mask", mask)
        self.embed = nn.Linear(obs_dim, self.n_tok * D)  # all tokens' own linear maps side by side
        nn.init.zeros_(self.embed.bias)
        with torch.no_grad():
            self.embed.weight.zero_()
            for i, g in enumerate(groups):  # each token's block: orthogonal, gain sqrt(2)
                self.embed.weight[i * D : (i + 1) * D, g] = nn.init.orthogonal_(
                    torch.empty(D, len(g)), math.sqrt(2)
                )
        self.w_qkv = nn.Linear(
            D, 3 * D, bias=False
        )  # W_i^Q, W_i^K, W_i^V of all heads side by side
        self.w_o = nn.Linear(D, D, bias=False)
        self.out = nn.Sequential(
            layer_init(nn.Linear(self.n_tok * D, F)), nn.ReLU(), layer_init(nn.Linear(F, 1), 1.0)
        )

    def self_attention(self, X):
        """Multi-head self-attention over tokens X (B, N, D)."""
        B, N, _ = X.shape
        Q, K, V = (
            self.w_qkv(X).view(B, N, 3, self.h, self.dk).permute(2, 0, 3, 1, 4)
        )  # Eq. 27, each (B, h, N, dk)
        A = torch.softmax(Q @ K.transpose(-2, -1) / math.sqrt(self.dk), -1)  # Eq. 28
        heads = A @ V  # Eq. 29
        return self.w_o(heads.transpose(1, 2).reshape(B, N, self.h * self.dk))  # Eq. 30

    def forward(self, obs):
        if not self.attn:
            return self.net(obs).squeeze(-1)
        W = self.embed.weight * self.mask.T  # block structure: one linear map per token
        X = torch.relu(nn.functional.linear(obs, W, self.embed.bias)).view(
            -1, self.n_tok, W.shape[0] // self.n_tok
        )
        X = X + self.self_attention(X)
        return self.out(X.flatten(1)).squeeze(-1)


# == §4.3: Ornstein-Uhlenbeck exploration (Eq. 25-26) ====================================
# One process per env and action dimension, reset at episode starts from the stationary law.
def ou_step(x, eps, theta, sigma, dt, mu=0.0):
    """One step of the discretised OU process, eps ~ N(0, 1)."""
    return x + theta * (mu - x) * dt + sigma * math.sqrt(dt) * eps  # Eq. 26


def ou_stationary_std(theta, sigma, dt):
    """Eq. 26 is an AR(1) process with coefficient 1 - theta dt; its stationary std is
    sigma sqrt(dt / (1 - (1 - theta dt)^2))."""
    return sigma * math.sqrt(dt / (1.0 - (1.0 - theta * dt) ** 2))


class OUNoise:
    """OU noise of shape (num_envs, act_dim). unit=True divides by the stationary std (PPO's draw
    n_t, which replaces the N(0, 1) draw of a = mean + std n); unit=False gives the raw process
    (DDPG's additive noise)."""

    def __init__(self, shape, cfg, rng, unit=True):
        self.cfg, self.rng, self.shape = cfg, rng, shape
        self.std = ou_stationary_std(cfg.ou_theta, cfg.ou_sigma, cfg.ou_dt)
        self.scale = 1.0 / self.std if unit else 1.0
        self.x = rng.standard_normal(shape) * self.std  # x_0 from the stationary law

    def __call__(self):
        """The current noise; then advance every process by one step."""
        n, c = self.x * self.scale, self.cfg
        self.x = ou_step(
            self.x, self.rng.standard_normal(self.shape), c.ou_theta, c.ou_sigma, c.ou_dt
        )
        return n

    def reset(self, done):
        """Restart the processes of envs whose episode ended."""
        if done.any():
            self.x[done] = self.rng.standard_normal((int(done.sum()), self.shape[1])) * self.std


# == §3: PPO (Eq. 4-7) with generalised advantage estimation =============================
# One implementation for all five variants; the flags only change the actor, the critic and the
# noise.
def ou_conditional(mean, std, n_prev, start, rho):
    """The law of a_t = mean + std n_t when n_t is the unit OU process: given the previous draw, n_t
    ~ N(rho n_{t-1}, 1 - rho^2) with rho = 1 - theta dt, so a_t ~ N(mean + std rho n_{t-1}, std
    sqrt(1 - rho^2)); at an episode start n_t is fresh, N(0, 1). In the update n_{t-1} must be a
    function of the parameters too: n_{t-1} = (a_{t-1} - mean(s_{t-1})) / std(s_{t-1}) with the
    networks being updated (PPOAgent.evaluate_actions, likelihood "recomputed"). Holding the draw
    stored at acting time fixed ("stored") drops that dependence and biases the policy gradient, as
    the marginal N(mean, std) does."""
    fresh = start.unsqueeze(-1) if torch.is_tensor(start) else start[..., None]
    return (
        mean + (1 - fresh) * std * rho * n_prev,
        std * (fresh + (1 - fresh) * math.sqrt(1 - rho * rho)),
    )


def gaussian_logp(a, mean, std):
    """log N(a; mean, std), summed over action dimensions
    (torch tensors, or numpy arrays while acting)."""
    log = torch.log if torch.is_tensor(std) else np.log
    return (-0.5 * ((a - mean) / std) ** 2 - log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)


def gaussian_entropy(std):
    """Entropy S of the diagonal Gaussian (Eq. 7)."""
    return (std.log() + 0.5 + 0.5 * math.log(2 * math.pi)).sum(-1)


def gae(rewards, values, terminated, truncated, final_values, last_value, gamma, lam):
    """Generalised advantage estimation (the A_t of Eq. 5) over a rollout shaped (T, N).
    values[t] = V(s_t); last_value = V(s_T) after the rollout. After a terminated step the future is
    worth 0; after a truncated one (time limit, not terminal) it is worth final_values[t] = V(final
    observation). Either way the advantage sum stops there, because the next row belongs to a new
    episode. Returns (advantages, value targets)."""
    T, adv, running = len(rewards), np.zeros_like(rewards), np.zeros_like(last_value)
    for t in reversed(range(T)):
        next_value = values[t + 1] if t + 1 < T else last_value
        next_value = np.where(truncated[t], final_values[t], next_value)
        next_value = np.where(terminated[t], 0.0, next_value)
        delta = rewards[t] + gamma * next_value - values[t]
        running = delta + gamma * lam * (1.0 - (terminated[t] | truncated[t])) * running
        adv[t] = running
    return adv, adv + values  # V_target of Eq. 6


def ppo_loss(logp, old_logp, adv, value, v_target, entropy, clip_eps, c1, c2):
    """The loss of Eq. 7 to minimise, with its parts."""
    ratio = (logp - old_logp).exp()  # Eq. 4
    l_clip = torch.min(ratio * adv, ratio.clamp(1 - clip_eps, 1 + clip_eps) * adv).mean()  # Eq. 5
    l_value = ((value - v_target) ** 2).mean()  # Eq. 6
    s = entropy.mean()
    loss = -l_clip + c1 * l_value - c2 * s  # Eq. 7
    return loss, dict(
        l_clip=l_clip.item(),
        l_value=l_value.item(),
        entropy=s.item(),
        approx_kl=((ratio - 1) - ratio.log()).mean().item(),
        clip_frac=((ratio - 1).abs() > clip_eps).float().mean().item(),
    )


class PPOAgent:
    """Actor, critic, optimiser and the state carried from one rollout to the next
    (the last observation, the recurrent state, the episode-start flags, the OU noise)."""

    def __init__(self, cfg, envs, obs, rng, device, actor_init=None):
        self.cfg, self.envs, self.obs, self.rng, self.device = cfg, envs, obs, rng, device
        N, A = envs.num_envs, envs.act_dim
        self.actor = Actor(envs.obs_dim, A, cfg).to(device)
        if actor_init is not None:  # a policy to start from (the study's cloned ones)
            self.actor.load_state_dict(actor_init)
        self.critic = Critic(envs.obs_dim, cfg, getattr(envs, "obs_layout", None)).to(device)
        self.params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.opt = torch.optim.Adam(self.params, lr=cfg.lr, eps=1e-5, fused=cfg.device == "cpu")
        self.noise = OUNoise((N, A), cfg, rng) if cfg.ou else None
        self.state = torch.zeros(
            N, self.actor.state_size, device=device
        )  # the recurrent state (none without a GRU)
        self.start = np.ones(N, np.float32)  # 1.0: this step begins an episode
        self.n_prev = np.zeros((N, A))  # the previous step's noise draw n_{t-1}
        # the previous step's observation, action and recurrent input state (the recomputed n_{t-1})
        self.prev = dict(
            obs=np.zeros_like(self.obs),
            act=np.zeros((N, A), np.float32),
            state=np.zeros((N, self.actor.state_size), np.float32),
        )
        self.likelihood = (
            cfg.ou_likelihood if cfg.ou else "iid"
        )  # i.i.d. noise: N(mean, std) is exact
        self.rho = 1.0 - cfg.ou_theta * cfg.ou_dt

    def draw(self):
        """n_t: the OU sample scaled to unit variance, else i.i.d. N(0, 1)."""
        return (
            self.noise()
            if self.noise is not None
            else self.rng.standard_normal((self.envs.num_envs, self.envs.act_dim))
        )

    @torch.no_grad()
    def rollout(self, log):
        """Act cfg.rollout steps in every env (yielding each step's actions, sent env.step's
        results back); returns the rollout as (T, N, ...) tensors, or None if the budget ended
        during it. The critic is not needed while acting, so V(s_t),
        V(final_obs) of truncated steps and V(s_T) are computed after the loop, in one batch
        (the same numbers, much faster)."""
        cfg, envs, dev = self.cfg, self.envs, self.device
        T, N, A, D = cfg.rollout, envs.num_envs, envs.act_dim, envs.obs_dim
        z = lambda *shape, dtype=np.float32: np.zeros(
            (T, N, *shape), dtype
        )  # one row per step and env
        buf = dict(
            obs=z(D),
            act=z(A),
            logp=z(),
            state=z(self.actor.state_size),
            start=z(),
            final_obs=z(D),
            n_prev=z(A),
            reward=z(dtype=np.float64),
            terminated=z(dtype=bool),
            truncated=z(dtype=bool),
        )
        for t in range(T):
            if (
                self.actor.state_size
            ):  # a recurrent policy: its state zeroed where an episode begins
                self.state = self.actor.reset_state(
                    self.state, torch.as_tensor(self.start, device=dev)
                )
                buf["state"][t] = self.state.cpu().numpy()
            buf["obs"][t], buf["start"][t] = self.obs, self.start
            mean, std, self.state = self.actor(torch.as_tensor(self.obs, device=dev), self.state)
            mean, std, noise = mean.cpu().numpy(), std.cpu().numpy(), self.draw()
            a = mean + std * noise  # the action noise: n_t, OU or N(0, 1)
            buf["act"][t], buf["n_prev"][t] = a, self.n_prev
            if self.likelihood in ("recomputed", "stored"):
                mean, std = ou_conditional(mean, std, self.n_prev, self.start, self.rho)
            buf["logp"][t] = gaussian_logp(a, mean, std)
            self.n_prev = noise
            self.obs, reward, term, trunc, info = yield a  # env.step(a), by step_together
            buf["reward"][t], buf["terminated"][t], buf["truncated"][t] = (
                reward * cfg.reward_scale,
                term,
                trunc,
            )
            buf["final_obs"][t, trunc] = info["final_obs"][trunc]  # to bootstrap the time limit
            done = info["done"]
            if self.noise is not None:
                self.noise.reset(done)
            self.start = done.astype(np.float32)
            self.n_prev[done] = 0.0
            if log.step(info, N):
                return None
        for k in (
            "obs",
            "act",
            "state",
        ):  # each step's previous one: the rows shifted, the last rollout's in front
            buf["prev_" + k] = np.concatenate([self.prev[k][None], buf[k][:-1]])
        self.prev = {k: buf[k][-1].copy() for k in ("obs", "act", "state")}
        buf["first"] = np.repeat(
            (np.arange(T) == 0).astype(np.float32)[:, None], N, 1
        )  # the rollout's first step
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
        adv, v_target = gae(
            buf["reward"],
            buf["value"],
            buf["terminated"],
            buf["truncated"],
            buf["final_value"],
            buf["last_value"],
            cfg.gamma,
            cfg.gae_lambda,
        )
        out = {
            k: torch.as_tensor(buf[k], device=dev)
            for k in (
                "obs",
                "act",
                "logp",
                "state",
                "start",
                "first",
                "n_prev",
                "prev_obs",
                "prev_act",
                "prev_state",
            )
        }
        return dict(
            out,
            adv=torch.as_tensor(adv, dtype=torch.float32, device=dev),
            v_target=torch.as_tensor(v_target, dtype=torch.float32, device=dev),
        )

    def minibatches(self, buf):
        """One epoch of minibatches. Feed-forward: shuffled single transitions. GRU: the rollout of
        each env cut into chunks of cfg.chunk steps, shuffled as whole chunks (time-major (L,
        chunks, ...)), each with the recurrent state stored at its first step (state0) and at the
        step before it (state_prev, for the recomputed OU likelihood)."""
        cfg = self.cfg
        keys = (
            "obs",
            "act",
            "logp",
            "adv",
            "v_target",
            "start",
            "first",
            "n_prev",
            "prev_obs",
            "prev_act",
        )
        T, N = buf["logp"].shape
        if not cfg.gru:
            flat = {k: buf[k].reshape(T * N, *buf[k].shape[2:]) for k in keys}
            order = torch.as_tensor(self.rng.permutation(T * N), device=self.device)
            for i in range(0, T * N, cfg.minibatch):
                yield {k: v[order[i : i + cfg.minibatch]] for k, v in flat.items()}
            return
        L = cfg.chunk
        C = T // L * N  # chunk c = (k, n): steps kL..kL+L-1 of env n
        seq = {
            k: buf[k]
            .reshape(T // L, L, N, *buf[k].shape[2:])
            .transpose(0, 1)
            .reshape(L, C, *buf[k].shape[2:])
            for k in keys
        }
        state0, state_prev = buf["state"][::L].reshape(C, -1), buf["prev_state"][::L].reshape(C, -1)
        order = torch.as_tensor(self.rng.permutation(C), device=self.device)
        per = max(1, cfg.minibatch // L)
        for i in range(0, C, per):
            idx = order[i : i + per]
            mb = {k: v[:, idx] for k, v in seq.items()}
            mb["state0"], mb["state_prev"] = state0[idx], state_prev[idx]
            yield mb

    def evaluate_actions(self, mb):
        """New log-probs, entropies and values of a minibatch, flattened to (B,). With the
        recomputed OU likelihood the policy also runs on each step's previous state (for the GRU:
        the step before each chunk from its stored input state, then the chunk), so that
        n_{t-1} = (a_{t-1} - mean(s_{t-1})) / std(s_{t-1}) carries the gradient."""
        recompute = self.likelihood == "recomputed"
        if self.cfg.gru:  # chunks replayed from their stored recurrent state
            mean, std = self.actor.forward_sequence(mb["obs"], mb["state0"], mb["start"])
            if (
                recompute
            ):  # the step before each chunk from its stored input state, then the chunk's
                m0, s0, _ = self.actor(mb["prev_obs"][0], mb["state_prev"])
                prev_mean, prev_std = (
                    torch.cat([m0[None], mean[:-1]]),
                    torch.cat([s0[None], std[:-1]]),
                )
        elif recompute:  # s_t and s_{t-1} in one batch
            mean, std, _ = self.actor(torch.cat([mb["obs"], mb["prev_obs"]]))
            (mean, prev_mean), (std, prev_std) = mean.chunk(2), std.chunk(2)
        else:
            mean, std, _ = self.actor(mb["obs"])
        if self.likelihood in ("recomputed", "stored"):
            n_prev = mb["n_prev"]
            if (
                recompute
            ):  # at a rollout's first step the previous step is the previous rollout's, taken with
                # older parameters: its draw is data, as the stored recurrent state is
                n_prev = torch.where(
                    mb["first"].unsqueeze(-1) > 0, n_prev, (mb["prev_act"] - prev_mean) / prev_std
                )
            mean, std = ou_conditional(mean, std, n_prev, mb["start"], self.rho)
        logp = gaussian_logp(mb["act"], mean, std).reshape(-1)
        return (
            logp,
            gaussian_entropy(std).reshape(-1),
            self.critic(mb["obs"].reshape(-1, mb["obs"].shape[-1])),
        )

    def update(self, buf):
        """cfg.epochs passes of minibatch Adam steps on the loss of Eq. 7."""
        cfg, stats = self.cfg, {}
        for _ in range(cfg.epochs):
            for mb in self.minibatches(buf):
                logp, entropy, value = self.evaluate_actions(mb)
                adv = mb["adv"].reshape(-1)
                if cfg.norm_adv and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                loss, stats = ppo_loss(
                    logp,
                    mb["logp"].reshape(-1),
                    adv,
                    value,
                    mb["v_target"].reshape(-1),
                    entropy,
                    cfg.clip_eps,
                    cfg.vf_coef,
                    cfg.ent_coef,
                )
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
                self.opt.step()
        return stats


def train_ppo(cfg, envs, obs, log, rng, device, actor_init=None):
    """Algorithm 1 of the paper: alternate rollouts and PPO updates until the budget ends. A
    generator from obs, the envs' first observation: it yields each vector step's actions, is sent
    env.step's results (step_together steps the envs) and returns the networks' state dicts."""
    agent = PPOAgent(cfg, envs, obs, rng, device, actor_init)
    while True:
        if cfg.anneal_lr:  # to 0 at the end of whichever budget ends first
            frac = max(0.0, 1.0 - log.budget_used())
            for g in agent.opt.param_groups:
                g["lr"] = frac * cfg.lr
        log.checkpoint(agent.actor)
        buf = yield from agent.rollout(log)
        if buf is None:
            return dict(actor=agent.actor.state_dict(), critic=agent.critic.state_dict())
        log.update_stats = agent.update(agent.advantages(buf))


# == §5.3: DDPG, the off-policy baseline (Lillicrap et al. 2016) =========================
# Deterministic actor, Q critic, replay buffer, target networks with soft updates, OU exploration
# noise.
class DDPGActor(nn.Module):
    """mu(s) = tanh(FC(FC(s) + ReLU, FC + ReLU)), deterministic."""

    def __init__(self, obs_dim, act_dim, width):
        super().__init__()
        self.net = nn.Sequential(*mlp(obs_dim, width, act_dim, 0.01), nn.Tanh())
        self.state_size = 0

    def forward(self, obs):
        return self.net(obs)


class QCritic(nn.Module):
    """Q(s, a): the MLP on the concatenation [s, a]; with twin a second one, and both=True gives
    (2, N) where there are two (the clipped double Q of TD3, beyond the paper)."""

    def __init__(self, obs_dim, act_dim, width, twin=False):
        super().__init__()
        self.net = mlp(obs_dim + act_dim, width, 1, 1.0)
        self.net2 = mlp(obs_dim + act_dim, width, 1, 1.0) if twin else None

    def forward(self, obs, act, both=False):
        x = torch.cat([obs, act], -1)
        q = self.net(x).squeeze(-1)
        return torch.stack([q, self.net2(x).squeeze(-1)]) if both and self.net2 is not None else q


def soft_update(target, source, tau):
    """theta_target <- tau * theta + (1 - tau) * theta_target, parameter by parameter."""
    with torch.no_grad():  # one fused call for all parameters: tp + tau * (p - tp)
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


class ReplayBuffer:
    """A numpy ring of transitions (s, a, r, s', terminated). s' is the final observation
    when an episode ended, and only termination (not truncation) cuts the bootstrap."""

    def __init__(self, size, obs_dim, act_dim):
        self.size, self.n, self.i = size, 0, 0
        self.obs, self.next_obs, self.act = (
            np.zeros((size, d), np.float32) for d in (obs_dim, obs_dim, act_dim)
        )
        self.rew, self.term = np.zeros(size, np.float32), np.zeros(size, np.float32)

    def add(self, obs, act, rew, next_obs, term):
        k = len(obs)
        idx = (self.i + np.arange(k)) % self.size
        self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx], self.term[idx] = (
            obs,
            act,
            rew,
            next_obs,
            term,
        )
        self.i, self.n = (self.i + k) % self.size, min(self.n + k, self.size)

    def sample(self, rng, batch, device):
        idx = rng.integers(self.n, size=batch)
        t = lambda x: torch.as_tensor(x[idx], device=device)
        return t(self.obs), t(self.act), t(self.rew), t(self.next_obs), t(self.term)


@torch.no_grad()
def bellman_target(r, term, s2, actor_t, critic_t, gamma):
    """y = r + gamma (1 - terminated) Q'(s', mu'(s')) with the target networks
    (two critics: the smaller Q')."""
    q = critic_t(s2, actor_t(s2), both=True)
    return r + gamma * (1.0 - term) * (q.min(0).values if q.dim() == 2 else q)


def ddpg_update(batch, actor, critic, actor_t, critic_t, opt_a, opt_c, cfg):
    """One gradient step on a replay batch (s, a, r, s', terminated): the critic towards
    the Bellman target, then the actor up dQ/da, then each target network a soft step
    towards its own network (two critics: each towards y, the actor up the first).
    Returns both losses."""
    s, a, r, s2, d = batch
    y = bellman_target(r, d, s2, actor_t, critic_t, cfg.gamma)
    c_loss = (
        ((critic(s, a, both=True) - y) ** 2).mean(-1).sum()
    )  # the sum of the critics' mean squared errors
    opt_c.zero_grad()
    c_loss.backward()
    opt_c.step()
    critic.requires_grad_(False)  # the actor's step needs dQ/da, not the critic's weight gradients
    a_loss = -critic(s, actor(s)).mean()
    opt_a.zero_grad()
    a_loss.backward()
    opt_a.step()
    critic.requires_grad_(True)
    soft_update(actor_t, actor, cfg.tau)
    soft_update(critic_t, critic, cfg.tau)
    return dict(q_loss=c_loss.item(), actor_loss=a_loss.item())


def train_ddpg(cfg, envs, obs, log, rng, device):
    """Act with mu(s) + OU noise, store every transition, and after learning_starts env
    steps take updates_per_step gradient steps per vector step. A generator, as train_ppo."""
    N, A = envs.num_envs, envs.act_dim
    actor = DDPGActor(envs.obs_dim, A, cfg.ddpg_hidden).to(device)
    critic = QCritic(envs.obs_dim, A, cfg.ddpg_hidden, cfg.twin_q).to(device)
    actor_t, critic_t = copy.deepcopy(actor), copy.deepcopy(critic)
    opt_a, opt_c = (
        torch.optim.Adam(net.parameters(), lr=cfg.lr, fused=cfg.device == "cpu")
        for net in (actor, critic)
    )
    buffer = ReplayBuffer(min(cfg.buffer_size, cfg.steps + N), envs.obs_dim, A)
    noise = OUNoise((N, A), replace(cfg, ou_theta=cfg.ddpg_ou_theta), rng, unit=False)
    while True:
        log.checkpoint(actor)
        if log.env_steps < cfg.learning_starts:
            a = rng.uniform(-1.0, 1.0, (N, A))
            noise()  # keep the noise stream aligned whatever learning_starts is
        else:
            with torch.no_grad():
                mu = actor(torch.as_tensor(obs, device=device)).cpu().numpy()
            a = np.clip(mu + noise(), -1.0, 1.0)  # the action noise: mu(s) + x_t of the OU process
        next_obs, reward, term, trunc, info = yield a  # env.step(a), by step_together
        buffer.add(obs, a, reward * cfg.reward_scale, info["final_obs"], term)
        noise.reset(info["done"])
        obs = next_obs
        if log.step(info, N):
            return dict(actor=actor.state_dict(), critic=critic.state_dict())
        if log.env_steps < cfg.learning_starts:
            continue
        for _ in range(cfg.updates_per_step):
            log.update_stats = ddpg_update(
                buffer.sample(rng, cfg.minibatch, device),
                actor,
                critic,
                actor_t,
                critic_t,
                opt_a,
                opt_c,
                cfg,
            )


# == Running and recording ===============================================================
# Builds the envs, counts the budget, evaluates, trains a run and writes its record (the record's
# parts and reading it back: runs.py; grid, report: the experiments package).
def variant_name(cfg):
    """The Table 3 name of a configuration's flags (the fields VARIANTS set), or "custom"."""
    flags = {k: getattr(cfg, k) for k in VARIANTS["PPO"]} | dict(ou=cfg.ou or cfg.algo == "ddpg")
    return next((k for k, v in VARIANTS.items() if v == flags), "custom")


def training_maps(cfg):
    """--maps as AmphibiousEnv's maps: None (the paper map), "fresh" or a count K."""
    return None if not cfg.maps else cfg.maps if cfg.maps == "fresh" else int(cfg.maps)


def make_env(cfg, num_envs, seed, evaluation=False, map_seed=None, heldout=False):
    """The default env factory: env.py's AmphibiousEnv with cfg.task and cfg.env_kwargs on map
    cfg.env (map_seed: an unseen map of its class; training: --maps; heldout: the first num_envs of
    --heldout; --guide residual: wrapped in scripted.ResidualEnv).
    Evaluation envs keep the protocol whatever env_kwargs say: the fixed start and goal with
    eval_jitter, no exploring starts. Any factory (cfg, num_envs, seed, evaluation)
    can replace it.

    The environment interface: the trainer needs only this, so any object that has it can
    replace AmphibiousEnv.
        env.num_envs, env.obs_dim, env.act_dim       ints
        env.obs_layout    [(part, numbers)] the observation's parts in order (the attention
                          critic's tokens; without it, --attn needs --attn-tokens scalars)
        obs, info = env.reset(seed=None)             obs float32 (N, obs_dim), about [-1, 1]
        obs, reward, terminated, truncated, info = env.step(actions)
                          actions (N, act_dim) in [-1, 1]
        info["done"]      (N,) bool, terminated | truncated; done envs reset in the same call
        info["final_obs"] (N, obs_dim) a finished episode's last observation (bootstraps
                          truncation)
        info["final"][k]  (N,) totals of the finished episodes (read where info["done"]):
                          return, steps, path_length, flight_length, ground_length, energy_J,
                          mode_switches, smoothness, success, collision, truncated; "position"
        info["position"]  (N, 3) positions after reset and after each step (the paths)"""
    from env import AmphibiousEnv, make_map, maps_of

    kw = dict(gamma=cfg.gamma, max_steps=cfg.max_steps, **json.loads(cfg.env_kwargs or "{}"))
    if evaluation:
        kw.update(start_jitter=cfg.eval_jitter, goal_jitter=cfg.eval_jitter, explore_starts=0.0)
    maps = (
        maps_of(cfg.env, cfg.heldout, num_envs)
        if heldout
        else None
        if evaluation
        else training_maps(cfg)
    )
    try:
        where = make_map(cfg.env, seed=map_seed) if maps is None else cfg.env
        env = AmphibiousEnv(
            env_id=where, num_envs=num_envs, seed=seed, task=cfg.task, maps=maps, **kw
        )
    except (ValueError, RuntimeError) as e:  # e.g. an env option of env_kwargs out of its range
        fail(str(e))
    if (
        cfg.guide == "residual"
    ):  # the policy learns a correction to the scripted controller (scripted.py)
        from scripted import ResidualEnv

        env = ResidualEnv(env)
    return env


CURVE = [
    "episode",
    "env_steps",
    "return",
    "success",
    "collision",
    "steps",
    "path_length",
    "flight_length",
    "ground_length",
    "energy_J",
    "mode_switches",
    "smoothness",
    "end_x",
    "end_y",
    "end_z",
]
EVALS = [
    "env_steps",
    "episodes",
    "success_rate",
    "collision_rate",
    "mean_return",
    "mean_energy_J",
    "mean_flight_length",
]
SELECTS = [
    "select_success_rate",
    "select_mean_return",
]  # evals.csv's columns of the --select-seed evaluation
METRICS = [
    "return",
    "success",
    "collision",
    "truncated",
    "steps",
    "path_length",
    "flight_length",
    "ground_length",
    "energy_J",
    "mode_switches",
    "smoothness",
]
NO_EPISODE_BUDGET = 10**9  # --steps or --seconds without --episodes: they end the run


class RunLog:
    """Counts env steps and episodes, writes curve.csv, keeps the bar, evaluates every
    cfg.eval_every env steps, and says when the budget has ended."""

    def __init__(self, cfg, curve_path=None, evaluator=None, selector=None, row=0):
        self.cfg, self.env_steps, self.rows, self.stop_reason, self.best = cfg, 0, [], None, None
        self.evaluator, self.selector, self.evals, self.next_eval, self.update_stats = (
            evaluator,
            selector,
            [],
            0,
            {},
        )
        # the wall time, s, at each evaluation's start (meta.json: evals.csv stays machine-free)
        self.eval_wall = []
        self.t0 = self.last_post = time.time()
        self.file = open(
            curve_path or os.devnull, "w", newline=""
        )  # no curve_path: rows kept, not written
        self.writer = csv.writer(self.file)
        self.writer.writerow(CURVE)
        self.by_steps = (
            cfg.steps < cfg.episodes * cfg.max_steps
        )  # the bar counts the budget that can end first
        self.bar = tqdm(
            total=cfg.steps if self.by_steps else cfg.episodes,
            unit="step" if self.by_steps else "ep",
            disable=not cfg.progress,
            dynamic_ncols=True,
            unit_scale=self.by_steps,
            desc=f"{variant_name(cfg)} env {cfg.env} seed {cfg.seed}",
            position=row or None,  # a population's members: a bar each, one under another
        )

    def step(self, info, n):
        """Record one vector step of n env steps; True when the budget has ended."""
        cfg, fin = self.cfg, info.get("final", {})
        self.env_steps += n
        done = np.flatnonzero(info["done"])
        for i in done[: max(0, cfg.episodes - len(self.rows))]:
            row = (
                [len(self.rows) + 1, self.env_steps]
                + [round(fin[k][i].item(), 4) for k in CURVE[2:-3]]
                + [round(float(v), 3) for v in fin["position"][i]]
            )
            self.rows.append([int(v) if isinstance(v, bool) else v for v in row])
            self.writer.writerow(self.rows[-1])
        self.bar.update(
            min(n, cfg.steps - self.bar.n)
            if self.by_steps
            else min(len(done), cfg.episodes - self.bar.n)
        )
        now = time.time()
        if now - self.last_post > 1.0 and self.rows:
            self.file.flush()
            recent = np.array([r[2:4] for r in self.rows[-100:]])  # return, success
            self.bar.set_postfix(
                success=f"{recent[:, 1].mean():.2f}",
                ret=f"{recent[:, 0].mean():.0f}",
                sps=f"{self.env_steps / (now - self.t0):.0f}",
            )
            self.last_post = now
        ended = dict(
            episodes=len(self.rows) >= cfg.episodes,
            steps=self.env_steps >= cfg.steps,
            seconds=bool(cfg.seconds) and now - self.t0 >= cfg.seconds,
        )
        self.stop_reason = next((k for k, v in ended.items() if v), None)
        return self.stop_reason is not None

    def budget_used(self):
        """The share used of whichever budget (episodes, env steps, seconds) is nearest its end."""
        used = [len(self.rows) / self.cfg.episodes, self.env_steps / self.cfg.steps]
        return min(
            1.0,
            max(used + ([(time.time() - self.t0) / self.cfg.seconds] if self.cfg.seconds else [])),
        )

    def checkpoint(self, actor):
        """Between updates: the deterministic evaluation every cfg.eval_every env
        steps (evals.csv)."""
        if self.evaluator is None or not self.cfg.eval_every or self.env_steps < self.next_eval:
            return
        self.next_eval = self.env_steps + self.cfg.eval_every
        self.eval_wall.append(round(time.time() - self.t0, 3))
        s = self.evaluator(actor)["summary"]
        self.evals.append(
            [self.env_steps, len(self.rows)] + [s[k] for k in EVALS[2:]] + self.select(actor)
        )

    def select(self, actor):
        """--select-seed's evaluation, [success, mean return] ([] without); keeps the best actor
        (a tie: the earlier)."""
        if self.selector is None:
            return []
        s = self.selector(actor)["summary"]
        score = [s["success_rate"], s["mean_return"]]
        if self.best is None or score > self.best[0]:
            self.best = (score, self.env_steps, copy.deepcopy(actor.state_dict()))
        return score

    def close(self):
        self.bar.close()
        self.file.close()


@torch.no_grad()
def evaluate(actor, env, seed, device, planner_resolution=0.0, progress=False):
    """One deterministic episode in each of env.num_envs envs (reset with seed, so the jittered
    starts and goals are the same for every policy): each episode's metrics, goal and path, and
    their summary. actor: DDPG's mu(s), or any module with state_size called as
    actor(obs, state) -> (action, std, state): the PPO Actor (its mean acts),
    scripted.ScriptedController. With planner_resolution, also the planner's optimum from the
    episode's own start to its goal (optimum_J) and the episode's energy_ratio to it. progress: a
    tqdm bar of the steps, then of the optima (ippo.py eval)."""
    obs, info = env.reset(seed=seed)
    N, goals = (
        env.num_envs,
        np.round(env.goal, 3).tolist() if hasattr(env, "goal") else [None] * env.num_envs,
    )
    maps = (
        [env.pool[k] for k in env.which]
        if hasattr(env, "which")
        else [getattr(env, "map", None)] * N
    )  # each episode's
    paths = (
        [[p] for p in np.asarray(info["position"]).tolist()]
        if "position" in info
        else [[] for _ in range(N)]
    )
    episodes, active = [None] * N, np.ones(N, bool)
    state = torch.zeros(N, actor.state_size, device=device)  # one episode per env: never reset
    bar = tqdm(desc=f"evaluating {N} episodes", unit="step", disable=not progress, leave=False)
    while active.any():
        bar.update()
        x = torch.as_tensor(
            obs, device=device
        )  # the action: the Gaussian's mean (PPO) or mu(s) (DDPG)
        a, _, state = (actor(x), None, state) if isinstance(actor, DDPGActor) else actor(x, state)
        obs, _, _, _, info = env.step(a.cpu().numpy())
        done = info["done"]
        pos = (
            np.where(done[:, None], info["final"]["position"], info["position"])
            if done.any()
            else info["position"]
        )
        for i in np.flatnonzero(active):
            paths[i].append(pos[i].tolist())
            if done[i]:
                m = {k: info["final"][k][i].item() for k in METRICS}
                episodes[i] = dict(
                    m, goal=goals[i], path=[[round(v, 3) for v in p] for p in paths[i]]
                )
                active[i] = False
    bar.close()
    if planner_resolution:
        from planner import optimum_energy

        for e, m in tqdm(
            list(zip(episodes, maps, strict=True)),
            desc="lattice optima",
            disable=not progress,
            leave=False,
        ):
            optimum = optimum_energy(m, planner_resolution, e["path"][0], e["goal"], env.cfg)
            e["optimum_J"], e["energy_ratio"] = optimum, e["energy_J"] / optimum
    return dict(seed=seed, episodes=episodes, summary=summarise(episodes))


def summarise(episodes):
    """Success rate, means over all episodes, and path metrics over the successful ones."""
    mean = lambda k, eps: float(np.mean([e[k] for e in eps])) if eps else None
    s = dict(
        n=len(episodes),
        success_rate=mean("success", episodes),
        collision_rate=mean("collision", episodes),
    )
    s.update(
        {
            "mean_" + k: mean(k, episodes)
            for k in (
                "return",
                "steps",
                "path_length",
                "flight_length",
                "ground_length",
                "energy_J",
                "smoothness",
                "mode_switches",
            )
        }
    )
    wins, ratio = (
        [e for e in episodes if e["success"]],
        ("energy_ratio",) if "energy_ratio" in episodes[0] else (),
    )
    for k in ("path_length", "flight_length", "ground_length", "energy_J") + ratio:
        s["success_mean_" + k] = mean(k, wins)
    return s


def summary_line(cfg, ev, map_seed=None):
    s, where = (
        ev["summary"],
        f"env {cfg['env']}" + (f" (map seed {map_seed})" if map_seed is not None else ""),
    )
    return (
        f"{cfg['variant']} {where} seed {cfg['seed']}: success {100 * s['success_rate']:.1f} % | "
        f"return {s['mean_return']:.1f} | energy {s['mean_energy_J'] / 1000:.2f} kJ | "
        f"path {s['mean_path_length']:.1f} m (flight {s['mean_flight_length']:.1f} m)"
        + (
            f" | {s['success_mean_energy_ratio']:.2f} x the optimum"
            if s.get("success_mean_energy_ratio")
            else ""
        )
    )


def build_actor(model, obs_dim, act_dim, cfg):
    """The actor of a saved model (model.pt), ready to evaluate."""
    actor = (
        DDPGActor(obs_dim, act_dim, cfg.ddpg_hidden)
        if cfg.algo == "ddpg"
        else Actor(obs_dim, act_dim, cfg)
    )
    actor.load_state_dict(model["actor"])
    return actor.eval()


def seed_everything(cfg):
    """One seed for every random source, each its own stream (SeedSequence spawns them: no shared
    bits): torch's initialisation, the env (the env seed) and the trainer's generator (action and OU
    noise, minibatches, replay, DDPG's random actions). Returns (the trainer's
    generator, env seed)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    env_stream, trainer_stream = np.random.SeedSequence(cfg.seed).spawn(2)
    return np.random.default_rng(trainer_stream), int(env_stream.generate_state(1)[0])


def step_together(envs, trainers, actions, on_end):
    """Run trainers (train_ppo's or train_ddpg's generators; member k acts in the k-th block of
    envs.num_envs / K envs, actions[k] its first actions) in one env: every vector step steps all
    members' envs in one call and sends each member its block of the results. A member whose
    budget has ended acts with zeros while the others go on: its envs' draws are its own, so no
    other member's numbers change. on_end(k, its state dicts) as member k's trainer returns."""
    n = envs.num_envs // len(trainers)

    def block(x, k):
        """Member k's part of a step's result x: its rows of a per-env array, a dict's values
        alike, anything else whole."""
        if isinstance(x, dict):
            return {key: block(v, k) for key, v in x.items()}
        if isinstance(x, np.ndarray) and x.ndim and len(x) == envs.num_envs:
            return x[k * n : (k + 1) * n]
        return x

    live, idle = dict(enumerate(actions)), np.zeros((n, envs.act_dim))
    while live:
        step = envs.step(np.concatenate([live.get(k, idle) for k in range(len(trainers))]))
        for k in list(live):
            # one member: its block is the whole step
            mine = tuple(step) if len(trainers) == 1 else tuple(block(x, k) for x in step)
            try:
                live[k] = trainers[k].send(mine)
            except StopIteration as end:
                del live[k]
                on_end(k, end.value)


def train(cfg, out=None, env_fn=None, evaluation=True, announce=False, actor_init=None):
    """Train one run, evaluate it, and with out write its run record: into a hidden folder beside
    out, renamed to out at the very end (a run cut off leaves nothing that looks finished). env_fn
    (num_envs, seed, evaluation) builds the envs (default: make_env). Returns config, curve rows,
    evaluation (None with evaluation=False), meta and model; announce: name the budget on stderr.
    actor_init: a state dict PPO's actor starts from (default: a fresh actor). One run is the
    population of one: train_together([cfg], [out], ...)."""
    return train_together([cfg], [out], env_fn, evaluation, announce, actor_init)[0]


def train_together(cfgs, outs=None, env_fn=None, evaluation=True, announce=False, actor_init=None):
    """Train runs that differ only in their seeds as one population in this process (ippo.py
    train --seeds): one env holds every member's envs (a list of seeds: member k's block runs as
    its seed's env alone; env_fn then gets that list), stepped in one call (step_together), and
    each member keeps its own networks, optimiser, generator, budget, evaluations and record. So
    a member's run is its seed's run alone, number for number (on one machine, bit for bit: the
    same computations on the same numbers); only the env's cost per call is shared. Each record
    (outs[k], as train's out) is written as its run ends: a population stopped midway keeps the
    records already written. Returns train's dicts in cfgs' order."""
    # the checks and the record's parts (runs.py imports ippo, so they are imported here)
    from runs import budget_text, check_config, check_new_folder, provenance

    def checked(cfg):
        cfg = replace(cfg, ou=cfg.ou or cfg.algo == "ddpg")  # DDPG explores with OU noise
        if cfg.variant not in ("", "custom") and cfg.variant != variant_name(cfg):
            fail(f"variant {cfg.variant} does not match the flags (use Config(**VARIANTS[v], ...))")
        check_config(cfg)
        return replace(cfg, variant=variant_name(cfg))

    cfgs, K = [checked(c) for c in cfgs], len(cfgs)
    seeds, outs = [c.seed for c in cfgs], outs or [None] * K
    alike = all(replace(c, seed=0) == replace(cfgs[0], seed=0) for c in cfgs)
    if not alike or len(set(seeds)) < K or len(outs) != K:
        fail("a population's runs differ in their seeds only, each seed once, an out each")
    finals = [Path(out) if out else None for out in outs]
    for final in filter(None, finals):
        check_new_folder(final, "--out")
    cfg = cfgs[0]  # the settings all members share
    unseen_seeds = range(1, cfg.unseen_maps + 1) if env_fn is None and evaluation else ()
    env_fn = env_fn or (lambda n, seed, evaluation: make_env(cfg, n, seed, evaluation))
    code, device = provenance(), torch.device(cfg.device)  # provenance: of the code that runs
    env_seeds = [seed_everything(c)[1] for c in cfgs]
    envs = env_fn(cfg.num_envs, env_seeds if K > 1 else env_seeds[0], False)
    if envs.num_envs != K * cfg.num_envs:
        fail(f"the env factory made {envs.num_envs} envs for {K} members of {cfg.num_envs}")
    # every member evaluates on the same episodes (evaluate resets these envs with their seed)
    eval_env = env_fn(cfg.eval_episodes, cfg.eval_seed, True) if evaluation else None
    heldout_env = (
        make_env(cfg, cfg.heldout_maps, cfg.eval_seed, True, heldout=True)
        if cfg.heldout_maps and evaluation
        else None
    )
    select_env = (
        env_fn(cfg.eval_episodes, cfg.select_seed, True) if cfg.select_seed and evaluation else None
    )
    evaluator = lambda actor: evaluate(actor, heldout_env or eval_env, cfg.eval_seed, device)
    selector = select_env and (lambda actor: evaluate(actor, select_env, cfg.select_seed, device))
    tmps = [None] * K
    for k, final in enumerate(finals):  # only now, so that a failed start leaves nothing behind
        if final is not None:
            final.parent.mkdir(parents=True, exist_ok=True)
            prefix = f".{final.name}.partial-{os.getpid()}-"
            tmps[k] = Path(tempfile.mkdtemp(prefix=prefix, dir=final.parent))
    results, logs = [None] * K, []
    try:
        logs += [
            RunLog(c, tmp and tmp / "curve.csv", evaluator if evaluation else None, selector, k)
            for k, (c, tmp) in enumerate(zip(cfgs, tmps, strict=True))
        ]
        if announce:
            print(f"ippo.py train: {budget_text(cfg)}", file=sys.stderr, flush=True)
        t0 = time.time()
        obs, _ = envs.reset(seed=env_seeds if K > 1 else env_seeds[0])
        n, trainers, actions = cfg.num_envs, [], []
        member = SimpleNamespace(  # a member's envs, as its trainer sees them
            num_envs=n,
            obs_dim=envs.obs_dim,
            act_dim=envs.act_dim,
            obs_layout=getattr(envs, "obs_layout", None),
        )
        for k, (c, log) in enumerate(zip(cfgs, logs, strict=True)):
            rng, _ = seed_everything(c)  # again: member k's networks from its seed, as alone
            first = obs[k * n : (k + 1) * n]
            trainers.append(
                train_ddpg(c, member, first, log, rng, device)
                if c.algo == "ddpg"
                else train_ppo(c, member, first, log, rng, device, actor_init)
            )
            actions.append(next(trainers[-1]))

        shared = SimpleNamespace(
            envs=envs,
            device=device,
            population=seeds,
            eval_env=eval_env,
            heldout_env=heldout_env,
            evaluation=evaluation,
            unseen_seeds=unseen_seeds,
            code=code,
            t0=t0,
        )

        def on_end(k, nets):
            logs[k].close()
            results[k] = finish_run(
                cfgs[k], nets, logs[k], time.time() - t0, finals[k], tmps[k], shared
            )
            tmps[k] = None  # renamed to its out: a finished record

        step_together(envs, trainers, actions, on_end)
        return results
    except BaseException:  # an error, Ctrl-C or SIGTERM: no partial folder is left behind
        for log in logs:
            log.close()
        for tmp in filter(None, tmps):
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def finish_run(cfg, nets, log, wall, final, tmp, shared):
    """A member's end: its final evaluations (the reported episodes, the unseen and held-out maps,
    the selected policy), its meta data and, with final, its record, written into tmp and renamed
    to final. shared: what every member of the population shares (train_together)."""
    from runs import versions, write_json  # the record's parts (runs.py imports ippo)

    envs, device, population = shared.envs, shared.device, shared.population
    eval_env, heldout_env, evaluation = shared.eval_env, shared.heldout_env, shared.evaluation
    model = dict(config=asdict(cfg), obs_dim=envs.obs_dim, act_dim=envs.act_dim, **nets)
    actor = build_actor(model, envs.obs_dim, envs.act_dim, cfg).to(device)
    ev = (
        evaluate(actor, eval_env, cfg.eval_seed, device, cfg.planner_resolution)
        if evaluation
        else None
    )
    unseen = [
        dict(
            map_seed=k,
            summary=evaluate(
                actor,
                make_env(cfg, cfg.eval_episodes, cfg.eval_seed, True, k),
                cfg.eval_seed,
                device,
            )["summary"],
        )
        for k in shared.unseen_seeds
    ]
    heldout = heldout_env and dict(
        evaluate(actor, heldout_env, cfg.eval_seed, device, cfg.planner_resolution),
        maps=[m.name for m in heldout_env.pool],
    )
    last_select = log.select(actor)  # the last policy is a candidate too
    best = log.best and dict(
        model, actor=log.best[2], selected_at=log.best[1]
    )  # the selected policy, if any
    ev_best = best and evaluate(
        build_actor(best, envs.obs_dim, envs.act_dim, cfg).to(device),
        eval_env,
        cfg.eval_seed,
        device,
        cfg.planner_resolution,
    )  # on the reported episodes
    share = 1 / len(population)  # a member's wall times: its share of the population's
    meta = dict(
        versions(),
        **shared.code,
        hostname=socket.gethostname(),
        platform=platform.platform(),
        command=" ".join(sys.argv),
        started=time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(shared.t0)),
        wall_time_s=wall * share,
        env_steps=log.env_steps,
        episodes=len(log.rows),
        steps_per_second=log.env_steps / max(wall * share, 1e-9),
        budget=dict(episodes=cfg.episodes, steps=cfg.steps, seconds=cfg.seconds),
        stop_reason=log.stop_reason,
        threads=cfg.threads,
        device=cfg.device,
        last_update=log.update_stats,
        eval_wall_time_s=[round(t * share, 3) for t in log.eval_wall + [wall] * bool(log.evals)],
    )  # evals.csv's rows
    if len(population) > 1:  # the seeds trained together, this one's among, and their time
        meta.update(population=population, population_wall_time_s=wall)
    if final is not None:
        torch.save(model, tmp / "model.pt")
        write_json(tmp / "config.json", asdict(cfg))
        write_json(tmp / "eval.json", ev)
        for name, extra in (
            ("unseen.json", unseen),
            ("heldout.json", heldout),
            ("eval_best.json", ev_best),
        ):
            if extra:
                write_json(tmp / name, extra)
        if best:
            torch.save(best, tmp / "model_best.pt")
        if log.evals:
            with open(tmp / "evals.csv", "w", newline="") as f:
                csv.writer(f).writerows(
                    [EVALS + (SELECTS if best else [])]
                    + log.evals
                    + [
                        [log.env_steps, len(log.rows)]
                        + [(heldout or ev)["summary"][k] for k in EVALS[2:]]
                        + last_select
                    ]
                )
        write_json(tmp / "meta.json", meta)  # written last of all: a finished record has it
        os.chmod(tmp, 0o755)
        os.rename(tmp, final)
    return dict(cfg=cfg, curve=log.rows, eval=ev, meta=meta, model=model)


# == The command line: `ippo.py train` (every Config field a flag) and `ippo.py eval` =====
# Its flags, their checks and the run records are runs.py's.
PROG = "ippo.py"  # the script that reports bad input (experiments/cli.py's main sets its own)


def fail(msg):
    """Stop with a one-line error that names the script
    (the command line's way to report bad input)."""
    raise SystemExit(f"{PROG}: error: {msg}")


def main(argv=None):
    from runs import build_parser, config_from_args, eval_run  # the flags, the checks, the record

    global PROG
    PROG = "ippo.py"
    args = (parser := build_parser()).parse_args(argv)
    if args.cmd is None:
        fail(
            f"choose a command: {', '.join(parser._subparsers._group_actions[0].choices)} (`python "
            "ippo.py COMMAND --help` says more; the grid, "
            "the report and the bench are `python -m experiments`'s)"
        )
    elif args.cmd == "train":
        cfg = config_from_args(args)
        seeds = args.seeds or [cfg.seed]
        if args.seeds and args.seed is not None:
            fail("give --seed or --seeds, not both")
        if len(seeds) > 1 and "{seed}" not in args.out:
            fail(f"--seeds: --out must hold {{seed}}, a folder per seed (got {args.out})")
        cfgs = [replace(cfg, seed=s) for s in seeds]
        outs = [args.out.replace("{seed}", str(s)) for s in seeds]
        for r in train_together(cfgs, outs, announce=True):
            print(summary_line(asdict(r["cfg"]), r["eval"]))
    else:
        eval_run(args.run, args.map_seed, args.episodes, args.save, args.best)


if __name__ == "__main__":  # this file is __main__ here, and runs.py imports it again as ippo:
    import ippo  # that copy's main runs, so that the flags, checks and trainer are one module's
    import runs

    runs.command_line(ippo.main)
