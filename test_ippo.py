"""Tests of ippo.py, each an executable example with numbers: a stub env through the real
rollout into GAE and DDPG's buffer, the clipped loss, the OU draws and the OU policy gradient,
the GRU replay, attention, DDPG, the selection of the policy, seeding and whole runs.
runs.py's records and checks: test_runs.py; the experiments package: test_experiments.py.
"""

import copy
import csv
import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import env
import experiments
import ippo
from env import AmphibiousEnv, Map, make_map
from planner import plan_energy_optimal
from runs import check_config  # (a test's `runs` is a folder)
from test_env import parts  # an observation layout's parts as slices

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "results" / "study"))
import study  # noqa: E402  (the learning study's tools, results/study/study.py)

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
    obs, _ = envs.reset(seed=seed)
    return ippo.PPOAgent(cfg, envs, obs, np.random.default_rng(seed), torch.device("cpu"))


def run_rollout(agent, log):
    """agent.rollout(log) in its envs, driven as training drives it (step_together)."""
    out, gen = [], agent.rollout(log)
    ippo.step_together(agent.envs, [gen], [next(gen)], lambda k, buf: out.append(buf))
    return out[0]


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
        buf = run_rollout(agent, ippo.RunLog(cfg))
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
    agent = ippo.PPOAgent(cfg, envs, envs.reset()[0], np.random.default_rng(0), torch.device("cpu"))
    with torch.no_grad():  # a policy whose mean depends strongly on the hidden state
        agent.actor.mean_head[2].weight.mul_(300.0)
    before = copy.deepcopy(agent.actor.state_dict())
    agent.update(agent.advantages(run_rollout(agent, ippo.RunLog(cfg))))
    assert not torch.equal(before["mean_head.2.bias"], agent.actor.state_dict()["mean_head.2.bias"])
    buf = agent.advantages(run_rollout(agent, ippo.RunLog(cfg)))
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
    buf = run_rollout(agent, ippo.RunLog(cfg))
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
        buf = agent.advantages(run_rollout(agent, ippo.RunLog(cfg)))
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
@pytest.mark.end_to_end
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


@pytest.mark.parametrize(
    "variant, budget",
    [
        ("PPO", dict(steps=512)),
        ("IPPO", dict(steps=512)),
        ("DDPG", dict(steps=384)),
        ("PPO_OU", dict(episodes=7)),  # the members' budgets end at different steps
    ],
)
def test_a_population_member_is_its_seeds_run_alone_bit_for_bit(variant, budget, tmp_path):
    """Seeds 3 and 4 trained together (train_together: one env, one call a step) and each
    alone: the same curve, evaluations, selection, final evaluation and networks, bit for bit,
    and the same record files apart from meta.json and the models' containers; with an episode
    budget the members stop at different steps and the others go on unchanged."""
    cfg = ippo.Config(
        **ippo.VARIANTS[variant],
        env=1,
        num_envs=4,
        rollout=32,
        chunk=8,
        minibatch=32,
        max_steps=40,
        learning_starts=128,
        eval_every=256,
        eval_episodes=3,
        select_seed=7,
        unseen_maps=1,
        planner_resolution=0.0,
        progress=False,
        **dict(dict(episodes=10**9, steps=10**9), **budget),
    )
    seeds = (3, 4)
    runs = tmp_path / "together"
    together = ippo.train_together(
        [ippo.replace(cfg, seed=s) for s in seeds], [runs / f"s{s}" for s in seeds]
    )
    for s, member in zip(seeds, together, strict=True):
        alone = ippo.train(ippo.replace(cfg, seed=s), out=tmp_path / f"alone-s{s}")
        assert member["meta"]["population"] == list(seeds) and "population" not in alone["meta"]
        meta = member["meta"]  # its wall times: its share of the population's
        assert meta["wall_time_s"] == meta["population_wall_time_s"] / len(seeds)
        assert member["curve"] == alone["curve"] and len(alone["curve"]) >= 7
        assert member["eval"] == alone["eval"]
        assert member["meta"]["env_steps"] == alone["meta"]["env_steps"]
        for part in ("actor", "critic"):
            for name, value in alone["model"][part].items():
                assert torch.equal(member["model"][part][name], value), (s, part, name)
        for f in ("curve.csv", "evals.csv", "eval.json", "unseen.json", "eval_best.json"):
            assert (runs / f"s{s}" / f).read_bytes() == (tmp_path / f"alone-s{s}" / f).read_bytes()
    steps = [m["meta"]["env_steps"] for m in together]
    assert len(set(steps)) == (2 if "episodes" in budget else 1), steps


def test_a_population_refuses_runs_that_differ_in_more_than_their_seeds():
    cfg = ippo.Config(progress=False, steps=64)
    for cfgs in (
        [cfg, ippo.replace(cfg, seed=1, lr=1e-3)],
        [cfg, cfg],
    ):
        with pytest.raises(SystemExit, match="differ in their seeds only, each seed once"):
            ippo.train_together(cfgs)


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


@pytest.mark.end_to_end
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


@pytest.mark.end_to_end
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
