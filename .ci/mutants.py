"""The test suite against plausible one-line bugs:
`python .ci/mutants.py [-k WORD] [--jobs N] [--check]`.

Each mutant below is one edit of env.py, planner.py, ippo.py, runs.py, a module of experiments/,
scripted.py or gymnasium_env.py (an exact line fragment and its replacement) that RL code is known
to get wrong.
For each, a copy of the kit gets the edit and the fast suite (`FAST=1 python -m pytest -x -q`) runs
on it: a mutant is caught when some test fails. The README's test section lists what this prints.
Exit status 1 if any mutant survives, or if a fragment no longer occurs exactly once (the code moved
on: mend the table). With --check no test runs: it only checks that each fragment occurs exactly
once in its file and that the file with the mutant still compiles (exit status 1 if one does
not)."""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent

MUTANTS = [  # (kind of bug, file, fragment, replacement)
    # -- the reward (Eq. 10-17) and the episode bookkeeping of env.py
    (
        "Eq. 10 distance term with the wrong sign",
        "env.py",
        "eta * (D_prev - D)",
        "eta * (D - D_prev)",
    ),
    (
        "Eq. 11 altitude penalty without its threshold",
        "env.py",
        "np.maximum(0.0, pos[:, 2] - cfg.delta)",
        "np.maximum(0.0, pos[:, 2])",
    ),
    (
        "Eq. 12 collision rewarded",
        "env.py",
        "r_collision = -cfg.mu * collided",
        "r_collision = cfg.mu * collided",
    ),
    (
        "Eq. 13 time penalty dropped",
        "env.py",
        "np.full(len(D), -cfg.k_time)",
        "np.full(len(D), 0.0)",
    ),
    (
        "Eq. 14 smoothness on the action, not its change",
        "env.py",
        "((a - a_prev) ** 2).sum(-1)",
        "(a ** 2).sum(-1)",
    ),
    (
        "Eq. 15 bell width multiplied, not divided",
        "env.py",
        "** 2) / cfg.sigma_over)",
        "** 2) * cfg.sigma_over)",
    ),
    (
        "Eq. 15 potential shaping without gamma",
        "env.py",
        "r_traversal = cfg.gamma * phi - phi_prev",
        "r_traversal = phi - phi_prev",
    ),
    (
        "Eq. 15 a wall counted as crossed at its near face",
        "env.py",
        "crossed = (along - m.wall_far) * m.wall_sign > 0",
        "crossed = (along - m.wall_near) * m.wall_sign > 0",
    ),
    (
        "Eq. 16 goal reward dropped",
        "env.py",
        "r_terminal = cfg.r_goal * success",
        "r_terminal = 0.0 * success",
    ),
    (
        "Eq. 17 one term left out of the sum",
        "env.py",
        "        + r_smooth\n",
        "",
    ),
    (
        "traversal potential not reset at an episode start",
        "env.py",
        "self.phi[idx] = traversal_potential(m.at(which), start, self.cfg)",
        "pass",
    ),
    (
        "previous action not reset at an episode start",
        "env.py",
        "self.pos[idx], self.vel[idx], self.prev_a[idx] = start, 0.0, 0.0",
        "self.pos[idx], self.vel[idx] = start, 0.0",
    ),
    ("previous action never updated", "env.py", "self.D, self.prev_a = D, a", "self.D = D"),
    (
        "distance to the goal never updated",
        "env.py",
        "self.D, self.prev_a = D, a",
        "self.prev_a = a",
    ),
    (
        "Eq. 1 energy: flight only if both ends fly",
        "env.py",
        "flying = (np.asarray(p0)[..., 2] > flight_z) | (np.asarray(p1)[..., 2] > flight_z)",
        "flying = (np.asarray(p0)[..., 2] > flight_z) & (np.asarray(p1)[..., 2] > flight_z)",
    ),
    (
        "ground and flight speed swapped",
        "env.py",
        "np.where(flying0, c.v_air, c.v_ground)",
        "np.where(flying0, c.v_ground, c.v_air)",
    ),
    (
        "no freeze after a mode change",
        "env.py",
        "switched, int(round(c.freeze_s / c.dt)),",
        "switched, 0,",
    ),
    ("time limit one step late", "env.py", 't["steps"] >= c.max_steps', 't["steps"] > c.max_steps'),
    (
        "final observation replaced by the reset's",
        "env.py",
        "final_obs[idx] = both[n:]",
        "final_obs[idx] = both[:n][idx]",
    ),
    (
        "actions not scaled into the unit ball",
        "env.py",
        "return a / np.maximum(np.sqrt((a * a).sum(-1, keepdims=True)), 1.0)",
        "return a",
    ),
    (
        "a collision that still reaches the goal",
        "env.py",
        "success = ~collided & (D <= c.goal_radius)",
        "success = D <= c.goal_radius",
    ),
    # -- several maps in one vector of envs (MapStack)
    (
        "a stacked map's rays read the first map's cells",
        "env.py",
        " + np.broadcast_to(which, o_shape).reshape(-1) * (n * n)",
        "",
    ),
    (
        "occupancy tests every point against the first map's boxes",
        "env.py",
        "return self.boxes.reshape(K, cb, 6)[which], self",
        "return self.boxes.reshape(K, cb, 6)[which * 0], self",
    ),
    (
        "occupancy tests every point against the first map's cylinders",
        "env.py",
        "self.cylinders.reshape(K, cc, 5)[which]",
        "self.cylinders.reshape(K, cc, 5)[0]",
    ),
    (
        "stacked cell lists keep each map's own obstacle ids",
        "env.py",
        "stacked = np.where(own_ids < n, own_ids + k * c, len(pad[0]) - 1)",
        "stacked = np.where(own_ids < n, own_ids, len(pad[0]) - 1)",
    ),
    (
        "later episodes keep their first map",
        "env.py",
        "self.which[idx] = self._drawn(idx, lambda g, k: g.integers(len(self.pool), size=k))",
        "pass",
    ),
    (
        "a replaced map's cell lists not rewritten (the old map's obstacles stay)",
        "env.py",
        "for kind, reach in list(self._lists):\n            self._write_lists(kind, reach, slots)",
        "for kind, reach in []:\n            self._write_lists(kind, reach, slots)",
    ),
    (
        "fresh maps drawn but not stacked",
        "env.py",
        "m.replace(idx, [self.pool[i] for i in idx])",
        "pass",
    ),
    (
        "every env paid by the first env's walls",
        "env.py",
        "self.walls = m.at(self.which)",
        "self.walls = m.at(self.which * 0)",
    ),
    (
        "a reset keeps the maps the last episodes drew",
        "env.py",
        "np.arange(n) if self.fresh else np.tile(np.arange(per) % len(self.pool), self.members)",
        "self.which if hasattr(self, 'which') else np.zeros(n, int)",
    ),
    (
        "the kept optima's key leaves out the map's obstacles",
        "planner.py",
        "for a in (m.boxes, m.cylinders, m.size):",
        "for a in (m.size,):",
    ),
    (
        "a population's members draw from the first member's generator",
        "env.py",
        "draw(self.rngs[k], c) for k, c in zip(members, counts, strict=True)",
        "draw(self.rngs[0], c) for k, c in zip(members, counts, strict=True)",
    ),
    # -- networks (Fig. 7, Eq. 21-24, Fig. 10, Eq. 27-30)
    (
        "GRU reset gate not applied",
        "ippo.py",
        "h_cand = torch.tanh(xh + self.h_cand(r * h))",
        "h_cand = torch.tanh(xh + self.h_cand(h))",
    ),
    (
        "GRU replay does not zero the hidden state at episode starts",
        "ippo.py",
        "y, state = self.cell(xw[t], self.reset_state(state, starts[t]))",
        "y, state = self.cell(xw[t], state)",
    ),
    (
        "attention softmax over the queries",
        "ippo.py",
        "/ math.sqrt(self.dk), -1)",
        "/ math.sqrt(self.dk), -2)",
    ),
    (
        "attention without the 1/sqrt(d_k) scale",
        "ippo.py",
        "Q @ K.transpose(-2, -1) / math.sqrt(self.dk)",
        "Q @ K.transpose(-2, -1)",
    ),
    (
        "attention without its residual connection",
        "ippo.py",
        "X = X + self.self_attention(X)",
        "X = self.self_attention(X)",
    ),
    (
        "attention tokens see every feature",
        "ippo.py",
        "W = self.embed.weight * self.mask.T",
        "W = self.embed.weight",
    ),
    (
        "log std not clamped",
        "ippo.py",
        "return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()",
        "return mean, log_std.exp()",
    ),
    # -- OU noise (Eq. 25-26) and its likelihood
    (
        "OU step pushes away from the mean",
        "ippo.py",
        "x + theta * (mu - x) * dt",
        "x + theta * (x - mu) * dt",
    ),
    (
        "OU stationary std off",
        "ippo.py",
        "sigma * math.sqrt(dt / (1.0 - (1.0 - theta * dt) ** 2))",
        "sigma * math.sqrt(dt)",
    ),
    (
        "PPO's OU noise not reset at episode ends",
        "ippo.py",
        "                self.noise.reset(done)\n",
        "                pass\n",
    ),
    (
        "rollout conditions on the current draw",
        "ippo.py",
        "ou_conditional(mean, std, self.n_prev, self.start, self.rho)",
        "ou_conditional(mean, std, n, self.start, self.rho)",
    ),
    (
        "update holds the previous draw fixed (the biased gradient)",
        "ippo.py",
        '(mb["prev_act"] - prev_mean) / prev_std\n',
        '(mb["prev_act"] - prev_mean.detach()) / prev_std.detach()\n',
    ),
    (
        "previous draw's std held fixed",
        "ippo.py",
        '(mb["prev_act"] - prev_mean) / prev_std\n',
        '(mb["prev_act"] - prev_mean) / prev_std.detach()\n',
    ),
    (
        "previous draw recomputed at a rollout's first step",
        "ippo.py",
        'mb["first"].unsqueeze(-1) > 0,',
        'mb["first"].unsqueeze(-1) < 0,',
    ),
    (
        "GRU's previous step from the chunk's own state",
        "ippo.py",
        'self.actor(mb["prev_obs"][0], mb["state_prev"])',
        'self.actor(mb["prev_obs"][0], mb["state0"])',
    ),
    (
        "conditional law without the fresh draw at episode starts",
        "ippo.py",
        "mean + (1 - fresh) * std * rho * n_prev,",
        "mean + std * rho * n_prev,",
    ),
    (
        "previous step not carried to the next rollout",
        "ippo.py",
        "self.prev = {k: buf[k][-1].copy()",
        "self.prev = {k: buf[k][0].copy()",
    ),
    # -- PPO: rollout, GAE (Eq. 5-6), the loss (Eq. 4-7)
    (
        "GRU state not zeroed at episode starts while acting",
        "ippo.py",
        "self.state = self.actor.reset_state(\n"
        "                    self.state, torch.as_tensor(self.start, device=dev)\n"
        "                )",
        "pass",
    ),
    (
        "episode starts flagged only after termination",
        "ippo.py",
        "self.start = done.astype(np.float32)",
        "self.start = term.astype(np.float32)",
    ),
    (
        "truncation bootstrapped from the reset's observation",
        "ippo.py",
        'buf["final_obs"][t, trunc] = info["final_obs"][trunc]',
        'buf["final_obs"][t, trunc] = self.obs[trunc]',
    ),
    (
        "GAE treats truncation as termination",
        "ippo.py",
        "next_value = np.where(truncated[t], final_values[t], next_value)",
        "next_value = np.where(truncated[t], 0.0, next_value)",
    ),
    (
        "GAE runs on across episode ends",
        "ippo.py",
        "running = delta + gamma * lam * (1.0 - (terminated[t] | truncated[t])) * running",
        "running = delta + gamma * lam * (1.0 - terminated[t]) * running",
    ),
    (
        "GAE without lambda",
        "ippo.py",
        "running = delta + gamma * lam *",
        "running = delta + gamma *",
    ),
    ("value target without the values", "ippo.py", "return adv, adv + values", "return adv, adv"),
    (
        "clipped objective takes the max",
        "ippo.py",
        "l_clip = torch.min(ratio * adv,",
        "l_clip = torch.max(ratio * adv,",
    ),
    (
        "ratio inverted",
        "ippo.py",
        "ratio = (logp - old_logp).exp()",
        "ratio = (old_logp - logp).exp()",
    ),
    (
        "entropy bonus with the wrong sign",
        "ippo.py",
        "loss = -l_clip + c1 * l_value - c2 * s",
        "loss = -l_clip + c1 * l_value + c2 * s",
    ),
    (
        "Gaussian log-prob without the log std",
        "ippo.py",
        "(-0.5 * ((a - mean) / std) ** 2 - log(std) - 0.5",
        "(-0.5 * ((a - mean) / std) ** 2 - 0.5",
    ),
    (
        "GRU chunks start from the wrong stored state",
        "ippo.py",
        'state0, state_prev = buf["state"][::L].reshape(C, -1), '
        'buf["prev_state"][::L].reshape(C, -1)',
        'state0, state_prev = buf["prev_state"][::L].reshape(C, -1), '
        'buf["prev_state"][::L].reshape(C, -1)',
    ),
    (
        "learning-rate anneal over the step cap only",
        "ippo.py",
        "frac = max(0.0, 1.0 - log.budget_used())",
        "frac = max(0.0, 1.0 - log.env_steps / cfg.steps)",
    ),
    # -- DDPG
    (
        "DDPG stores the reset observation as s'",
        "ippo.py",
        'buffer.add(obs, a, reward * cfg.reward_scale, info["final_obs"], term)',
        "buffer.add(obs, a, reward * cfg.reward_scale, next_obs, term)",
    ),
    (
        "DDPG cuts the bootstrap at truncation",
        "ippo.py",
        'buffer.add(obs, a, reward * cfg.reward_scale, info["final_obs"], term)',
        'buffer.add(obs, a, reward * cfg.reward_scale, info["final_obs"], term | trunc)',
    ),
    (
        "DDPG's noise never reset",
        "ippo.py",
        '        noise.reset(info["done"])\n',
        "        pass\n",
    ),
    (
        "Bellman target bootstraps through termination",
        "ippo.py",
        "return r + gamma * (1.0 - term) *",
        "return r + gamma *",
    ),
    (
        "DDPG's target critic never updated",
        "ippo.py",
        "    soft_update(critic_t, critic, cfg.tau)\n",
        "    pass\n",
    ),
    (
        "actor trained on the stored action",
        "ippo.py",
        "a_loss = -critic(s, actor(s)).mean()",
        "a_loss = -critic(s, a).mean()",
    ),
    (
        "soft update towards the target",
        "ippo.py",
        "list(target.parameters()), list(source.parameters()), tau)",
        "list(target.parameters()), list(source.parameters()), 1 - tau)",
    ),
    # -- seeding and evaluation
    (
        "env and trainer on one stream",
        "ippo.py",
        "return np.random.default_rng(trainer_stream), int(env_stream.generate_state(1)[0])",
        "return np.random.default_rng(cfg.seed), cfg.seed",
    ),
    (
        "a population's members all sent the first member's block of the step",
        "ippo.py",
        "return x[k * n : (k + 1) * n]",
        "return x[:n]",
    ),
    (
        "a population's members' networks made without reseeding (the last seed's stream)",
        "ippo.py",
        "rng, _ = seed_everything(c)  # again",
        "rng = np.random.default_rng(np.random.SeedSequence(c.seed).spawn(2)[1])  # again",
    ),
    (
        "evaluation acts on a sample, not the mean",
        "ippo.py",
        "else actor(x, state)",
        "else (lambda m, s, h: (m + s * torch.randn_like(s), s, h))(*actor(x, state))",
    ),
    (
        "energy ratio against the fixed start's optimum",
        "ippo.py",
        'optimum_energy(m, planner_resolution, e["path"][0], e["goal"], env.cfg)',
        "optimum_energy(m, planner_resolution, m.start, m.goal, env.cfg)",
    ),
    (
        "energy cost per J, not per kJ",
        "env.py",
        "-cfg.energy_cost * energy / 1000.0",
        "-cfg.energy_cost * energy",
    ),
    # -- the energy-optimal planner (planner.py)
    (
        "planner: an edge flies only if both ends fly",
        "planner.py",
        "flying = (grid[src][..., 2] > cfg.flight_z) | (grid[dst][..., 2] > cfg.flight_z)",
        "flying = (grid[src][..., 2] > cfg.flight_z) & (grid[dst][..., 2] > cfg.flight_z)",
    ),
    (
        "planner: each edge relaxed in one direction only",
        "planner.py",
        "            np.minimum(dist[src], dist[dst] + cost, out=dist[src])\n",
        "",
    ),
    (
        "planner: edge lengths counted in steps along the axes",
        "planner.py",
        "length = res * math.sqrt(sum(k * k for k in o))",
        "length = res * sum(abs(k) for k in o)",
    ),
    (
        "planner: the lattice stops at the tallest obstacle's top",
        "planner.py",
        "int(tops.max() / res) + 2)",
        "int(tops.max() / res))",
    ),
    # -- DDPG's target, the ledger's verdicts, the Gymnasium adapter's episode statistics
    (
        "DDPG's target takes the actor's action, not the target actor's",
        "ippo.py",
        "y = bellman_target(r, d, s2, actor_t, critic_t, cfg.gamma)",
        "y = bellman_target(r, d, s2, actor, critic_t, cfg.gamma)",
    ),
    (
        "ledger verdict on the raw p, not Holm's",
        "experiments/ledger.py",
        'if row["holm_p"] < ALPHA and not row["ceiling"]:',
        'if row["p"] < ALPHA and not row["ceiling"]:',
    ),
    (
        "adapter's episode seconds counted from the reset",
        "gymnasium_env.py",
        "            self.started[done] = now\n",
        "",
    ),
    (
        "next-step autoreset returns the new start, not the last observation",
        "gymnasium_env.py",
        'obs, self.held = np.where(done[:, None], info["final_obs"], obs), done',
        "self.held = done",
    ),
    (
        "next-step autoreset passes the held env's action on",
        "gymnasium_env.py",
        "actions = np.where(held[:, None], 0.0, actions)",
        "actions = actions",
    ),
    (
        "a test two claims share counted twice in Holm",
        "experiments/ledger.py",
        "key = (e, a, b, label)",
        "key = (claim, e, a, b, label)",
    ),
    (
        "the paper's size ruled out where the interval holds it",
        "experiments/ledger.py",
        "outside = paper is not None and not lo <= paper <= hi",
        "outside = paper is not None and lo <= paper <= hi",
    ),
    # -- the LiDAR's directions and the env's option checks
    (
        "LiDAR elevation rays mirrored (up reads down)",
        "env.py",
        "np.broadcast_to(LIDAR_SIN_EL, ang.shape)",
        "np.broadcast_to(-LIDAR_SIN_EL, ang.shape)",
    ),
    (
        "LiDAR side rays mirrored (left reads right)",
        "env.py",
        "LIDAR_COS_EL * np.sin(ang)",
        "-LIDAR_COS_EL * np.sin(ang)",
    ),
    (
        "an option's type not checked (a string for a float)",
        "env.py",
        "else real if want is float else",
        "else True if want is float else",
    ),
    # -- DDPG's twin critics, the selected policy, the confirmatory study
    ("twin critics' target takes the larger Q'", "ippo.py", "q.min(0).values", "q.max(0).values"),
    (
        "twin critics' loss the mean of both, not their sum",
        "ippo.py",
        "** 2).mean(-1).sum()",
        "** 2).mean()",
    ),
    (
        "the selected policy kept by reference (training changes it)",
        "ippo.py",
        "copy.deepcopy(actor.state_dict())",
        "actor.state_dict()",
    ),
    (
        "a tie in the selection keeps the later policy",
        "ippo.py",
        "> self.best[0]",
        ">= self.best[0]",
    ),
    (
        "the last policy not a selection candidate",
        "ippo.py",
        "last_select = log.select(actor)",
        "last_select = []",
    ),
    (
        "the selection seed may be the reported one",
        "runs.py",
        "cfg.select_seed == cfg.eval_seed or not cfg.eval_every or cfg.heldout_maps",
        "not cfg.eval_every or cfg.heldout_maps",
    ),
    (
        "H2's energy effect a difference, not relative",
        "experiments/confirm.py",
        'relative %", heldout_ratio, -1, False, True)',
        'relative %", heldout_ratio, -1, False, False)',
    ),
    (
        "the confirmatory verdicts before the plan's runs are all in",
        "experiments/front.py",
        "        if len(recs) < len(planned):",
        "        if not recs:",
    ),
    (
        "Table 5's comparisons on the selected policies take the last ones",
        "experiments/ledger.py",
        'for metric, where in ((success, ""), (selected, SELECTED))',
        'for metric, where in ((success, ""), (success, SELECTED))',
    ),
    # -- the selection kept from the reported episodes; the re-evaluation check on other CPUs
    (
        "the selection evaluated on the reported episodes",
        "ippo.py",
        "evaluate(actor, select_env, cfg.select_seed, device)",
        "evaluate(actor, eval_env, cfg.eval_seed, device)",
    ),
    (
        "the statistical check's bound without sqrt(2 / n)",
        "runs.py",
        "z * a.std(ddof=1) * math.sqrt(2 / n)",
        "z * a.std(ddof=1)",
    ),
    (
        "a record of another CPU compared bit for bit",
        "runs.py",
        'if recorded_sig == here["cpu_signature"] and same_libraries:',
        "if same_libraries:",
    ),
    # -- the ledger's rows against the scripted controller
    (
        "against the rule: the claimed side flipped",
        "experiments/ledger.py",
        '"the rule does better" if high < 0 else',
        '"the rule does better" if low > 0 else',
    ),
    (
        "against the rule: a relative effect taken as a difference",
        "experiments/ledger.py",
        "shift = (lambda v, c=c: 100 * (v / c - 1)) if relative else (lambda v, c=c: v - c)",
        "shift = lambda v, c=c: v - c",
    ),
    (
        "the map generator's irregular shapes drawn in another order",
        "env.py",
        '"LTU"[rng.integers(3)]',
        '"LUT"[rng.integers(3)]',
    ),
    # -- the manifest's wall time and the comparison of two grids
    (
        "a population member's interval taken as its share, not the population's",
        "experiments/records.py",
        's + m.get("population_wall_time_s", m["wall_time_s"])',
        's + m["wall_time_s"]',
    ),
    (
        "the busy time counting an overlap twice",
        "experiments/records.py",
        "busy += max(0.0, end - max(start, reach))",
        "busy += end - start",
    ),
    (
        "two grids' cells compared old - new, not new - old",
        "experiments/compare.py",
        "diff = (m[1] - m[0],) + bootstrap_diff_ci(x[1], x[0]) if both else None",
        "diff = (m[0] - m[1],) + bootstrap_diff_ci(x[0], x[1]) if both else None",
    ),
    (
        "a seed evaluating alike whatever its energies",
        "experiments/compare.py",
        'abs(p["energy_J"] - q["energy_J"]) <= rel * max(1.0, abs(p["energy_J"]))',
        "True",
    ),
    (
        "a changed verdict not marked",
        "experiments/compare.py",
        'verdict_head(a["verdict"]) == verdict_head(b["verdict"])',
        "True",
    ),
    (
        "the bench's update clock never puts the trainer's updates back",
        "experiments/jobs.py",
        "        ippo.PPOAgent.update, ippo.ddpg_update = saved\n",
        "        pass\n",
    ),
    (
        "the bench's update clock timing only the PPO update",
        "experiments/jobs.py",
        "ippo.PPOAgent.update, ippo.ddpg_update = map(timed, saved)",
        "ippo.PPOAgent.update = timed(saved[0])",
    ),
    # -- the scripted controller as the base of a residual policy
    (
        "the residual controller's memory kept across episodes",
        "scripted.py",
        "state[torch.as_tensor(done)] = 0.0",
        "pass",
    ),
]


def copy_kit(tree, tmp):
    """The kit's code, scripts, tests and README from tree into tmp (with .ci/sameness.py, which the
    tests import), and its committed records (results/, which some tests read) linked from
    the kit itself."""
    for f in (
        "env.py",
        "planner.py",
        "ippo.py",
        "runs.py",
        "gymnasium_env.py",
        "scripted.py",
        "conftest.py",
        "reproduce.sh",
        "requirements.txt",
        "README.md",
    ):  # README.md: a test checks its verdict table
        shutil.copy2(Path(tree) / f, Path(tmp) / f)
    for f in Path(tree).glob("test_*.py"):
        shutil.copy2(f, Path(tmp) / f.name)
    shutil.copytree(
        Path(tree) / "experiments",
        Path(tmp) / "experiments",
        ignore=shutil.ignore_patterns("__pycache__"),
    )  # the package, module by module
    (Path(tmp) / ".ci").mkdir()
    shutil.copy2(
        Path(tree) / ".ci" / "sameness.py", Path(tmp) / ".ci" / "sameness.py"
    )  # the tests import it
    (Path(tmp) / "results").symlink_to(HERE / "results")


def test_files(tree, name):
    """The test files in tree, the one of the mutated file's module first (test_env.py for env.py,
    planner.py and gymnasium_env.py; test_experiments.py for the experiments package): with -x
    the suite stops at the first failure, which the module's own tests find soonest."""
    stem = "experiments" if name.startswith("experiments/") else Path(name).stem
    own = f"test_{dict(planner='env', gymnasium_env='env').get(stem, stem)}.py"
    files = sorted(f.name for f in Path(tree).glob("test_*.py"))
    return sorted(files, key=lambda f: f != own)


def run(mutant, timeout, tree=HERE):
    """Apply one mutant (None: none) to a copy of the kit in tree and run the fast suite on it:
    (caught, seconds, failing test)."""
    kind, name, old, new = mutant or (None, "ippo.py", "", "")
    with tempfile.TemporaryDirectory(prefix="mutant-") as tmp:
        copy_kit(tree, tmp)
        text = (Path(tmp) / name).read_text()
        if mutant and text.count(old) != 1:
            return None, 0.0, f"fragment occurs {text.count(old)} times in {name}"
        if mutant:
            (Path(tmp) / name).write_text(text.replace(old, new))
        t0 = time.time()
        try:
            p = subprocess.run(
                [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider"]
                + test_files(tmp, name),
                cwd=tmp,
                capture_output=True,
                text=True,
                timeout=timeout,
                env=dict(os.environ, FAST="1"),
            )
        except subprocess.TimeoutExpired:
            return True, timeout, "timed out (counted as caught)"
        failed = next(
            (line.split()[1] for line in p.stdout.splitlines() if line.startswith("FAILED")), ""
        )
        return p.returncode != 0, time.time() - t0, failed.split("::")[-1]


def check(mutants, tree=HERE):
    """Each mutant's fragment exactly once in its file, and that file with the mutant compiling:
    one line per mutant that fails either."""
    failures = []
    for kind, name, old, new in mutants:
        text = (Path(tree) / name).read_text()
        if text.count(old) != 1:
            failures.append(f"{name}: {kind}: the fragment occurs {text.count(old)} times")
            continue
        try:
            compile(text.replace(old, new), name, "exec")
        except (SyntaxError, ValueError) as e:
            failures.append(f"{name}: {kind}: the file with the mutant does not compile ({e})")
    return failures


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-k", default="", help="only the mutants whose kind contains this word")
    p.add_argument("--jobs", type=int, default=1, help="mutants tested side by side")
    p.add_argument(
        "--start", type=int, default=1, help="begin with the table's mutant N (to resume a pass)"
    )
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per mutant")
    p.add_argument(
        "--tree",
        default=HERE,
        help="the folder with env.py, ippo.py and the test files [default: the kit's]",
    )
    p.add_argument(
        "--md", default=None, help="also write the verdicts as a Markdown table to this file"
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="run no test: only check that each fragment occurs exactly once and that the file "
        "with the mutant compiles",
    )
    args = p.parse_args()
    todo = [m for m in MUTANTS[args.start - 1 :] if args.k.lower() in m[0].lower()]
    if args.check:
        failures = check(todo, args.tree)
        print("\n".join(failures + [f"{len(todo) - len(failures)} of {len(todo)} mutants apply"]))
        sys.exit(1 if failures else 0)
    failed, secs, test = run(None, args.timeout, args.tree)  # without a mutant every test must pass
    if failed:
        sys.exit(
            "mutants.py: the fast suite fails on the kit without a mutant "
            f"({test or 'see pytest'}): mend that first"
        )
    print(f"baseline {secs:5.0f} s  the fast suite passes on the kit as it is", flush=True)
    bad, rows = 0, ["| one-line bug | in | the first test that fails |", "|---|---|---|"]
    with ThreadPoolExecutor(args.jobs) as pool:
        for m, (caught, secs, test) in zip(
            todo, pool.map(lambda m: run(m, args.timeout, args.tree), todo), strict=True
        ):
            verdict = "caught" if caught else "MOVED" if caught is None else "SURVIVED"
            bad += not caught
            print(
                f"{verdict:8} {secs:5.0f} s  {m[1]:8} {m[0]}" + (f"  ({test})" if test else ""),
                flush=True,
            )
            rows.append(
                f"| {m[0]} | `{m[1]}` | "
                + (f"`{test}` |" if caught and test else f"**{verdict}** |")
            )
    print(f"{len(todo) - bad} of {len(todo)} mutants caught")
    if args.md:  # with the machine it ran on (runs.cpu_signature)
        code = (
            "import runs; print(runs.cpu_signature()[0], runs.cpu_signature()[1]['model'], "
            "sep=', ')"
        )
        machine = subprocess.run(
            [sys.executable, "-c", code], cwd=args.tree, capture_output=True, text=True
        ).stdout.strip()
        Path(args.md).write_text(
            "\n".join(rows) + f"\n\n{len(todo) - bad} of {len(todo)} mutants caught, on CPU "
            f"{machine}.\n"
        )
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
