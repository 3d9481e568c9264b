"""gymnasium_env.py: env.py's AmphibiousEnv as a Gymnasium (1.1 or later) vector env, for
learners written against that API (CleanRL's loops, Gymnasium's vector wrappers), and as a
Stable-Baselines3 VecEnv. The only file that imports gymnasium (stable_baselines3: only
sb3_vec_env): env.py and ippo.py run without them.

    from gymnasium_env import AmphibiousVectorEnv
    envs = AmphibiousVectorEnv(
        env_id=3, num_envs=16, seed=0
    )  # the learnable task; task="paper" for the paper's

Two autoreset modes (https://farama.org/Vector-Autoreset-Mode), named as SyncVectorEnv's
autoreset_mode: "SameStep" (the default, env.py's own: a step that ends an episode returns the
new first observation, the last one in infos["final_obs"]) or "NextStep" (Gymnasium's default,
which NormalizeObservation, TransformObservation and RecordEpisodeStatistics of
gymnasium.wrappers.vector expect: that step returns the last observation, the env's next step
its new first one, with reward 0). Stable-Baselines3's learners take sb3_vec_env with no glue:

    from gymnasium_env import sb3_vec_env
    model = stable_baselines3.PPO(
        "MlpPolicy", sb3_vec_env(env_id=3, num_envs=16, seed=0)
    ).learn(100_000)
"""

import time

import gymnasium as gym
import numpy as np

from env import AmphibiousEnv

MODES = (gym.vector.AutoresetMode.SAME_STEP, gym.vector.AutoresetMode.NEXT_STEP)


def boxes(e):
    """One env's observation and action spaces: float32 Boxes of e's bounds."""
    return (
        gym.spaces.Box(e.obs_low, e.obs_high, dtype=np.float32),
        gym.spaces.Box(e.act_low, e.act_high, dtype=np.float32),
    )


class AmphibiousVectorEnv(gym.vector.VectorEnv):
    """AmphibiousEnv(env_id, num_envs, seed, task, **overrides) with Box spaces, in either autoreset
    mode (an AutoresetMode or its value; metadata["autoreset_mode"] tells it), and infos as
    SyncVectorEnv's, each key with its "_key" mask: "position" (N, 3) after the step; where an
    episode ended, "final_info" (env.py's info["final"], 0 elsewhere); with same-step autoreset
    also "final_obs" (an object array, None elsewhere) and "episode" = {"r", "l", "t"} (return,
    length, seconds; also in final_info) as gymnasium.wrappers.vector.RecordEpisodeStatistics
    writes it. That wrapper is not needed there (it refuses the key; before Gymnasium 1.4 it
    miscounts same-step autoreset); with next-step autoreset it writes "episode" itself.

    Next-step autoreset, on env.py's same-step one: the step that ends an episode returns
    info["final_obs"] (env.py has already reset the env); the next one ignores that env's
    action and returns its new first observation, reward 0 and no flags. env.py steps all envs
    together, so that env is stepped too (holding it out would take a hook in env.py), with a
    zero action, which from a reset state moves nothing (position, velocity, heading, last action,
    freeze, distance, potential stay); the episode counters it advanced (env.py's totals) go back
    to the reset's zeros, so that step counts in no episode. (Should the zero action end the
    episode, with max_steps=1 or a start at the goal, env.py resets the env anew: that start is
    the one returned.)"""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(
        self,
        env_id=3,
        num_envs=16,
        seed=0,
        task="learnable",
        autoreset_mode="SameStep",
        **overrides,
    ):
        self.autoreset_mode = next((m for m in MODES if autoreset_mode in (m, m.value)), None)
        if self.autoreset_mode is None:
            raise ValueError(
                f"AmphibiousVectorEnv: unknown autoreset_mode {autoreset_mode!r} (choose "
                "'SameStep' or 'NextStep', or gym.vector.AutoresetMode's SAME_STEP or NEXT_STEP)"
            )
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        self.env = e = AmphibiousEnv(env_id, num_envs, seed, task, **overrides)
        self.num_envs, self.started = e.num_envs, np.full(e.num_envs, time.perf_counter())
        self.held = np.zeros(
            e.num_envs, bool
        )  # next-step: the envs that show their new start this step
        self.single_observation_space, self.single_action_space = boxes(e)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, e.num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, e.num_envs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs, info = self.env.reset(seed)
        self.started[:], self.held[:] = time.perf_counter(), False
        return obs, {"position": info["position"], "_position": np.ones(self.num_envs, bool)}

    def step(self, actions):
        held = self.held
        if held.any():  # next-step: the held envs wait (see the docstring)
            actions = np.where(held[:, None], 0.0, actions)
        obs, r, terminated, truncated, info = self.env.step(actions)
        done, fin, now, position = (
            info["done"] & ~held,
            info["final"],
            time.perf_counter(),
            info["position"],
        )
        if held.any():
            for total in self.env.totals.values():
                total[held] = 0.0
            r, terminated, truncated = np.where(held, 0.0, r), terminated & ~held, truncated & ~held
        if self.autoreset_mode == gym.vector.AutoresetMode.NEXT_STEP:
            obs, self.held = np.where(done[:, None], info["final_obs"], obs), done
            position = np.where(done[:, None], fin["position"], position)
        infos = {"position": position, "_position": np.ones(self.num_envs, bool)}
        if done.any():
            final_info = dict(
                {k: np.nan_to_num(v) for k, v in fin.items()}, **{"_" + k: done for k in fin}
            )
            infos.update(final_info=final_info, _final_info=done)
        if done.any() and self.autoreset_mode == gym.vector.AutoresetMode.SAME_STEP:
            episode = {
                "r": np.where(done, fin["return"], 0.0),
                "l": np.where(done, fin["steps"], 0).astype(int),
                "t": np.where(done, np.round(now - self.started, 6), 0.0),
            }
            self.started[done] = now
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = info["final_obs"][i]
            final_info.update(episode=episode, _episode=done)
            infos.update(final_obs=final_obs, _final_obs=done, episode=episode, _episode=done)
        return obs, r, terminated, truncated, infos


def sb3_vec_env(env_id=3, num_envs=16, seed=0, task="learnable", **overrides):
    """AmphibiousEnv(env_id, num_envs, seed, task, **overrides) as a Stable-Baselines3 VecEnv, with
    its same-step autoreset: reset() returns the observations; step() the observations, rewards,
    dones and a list of infos, each with "TimeLimit.truncated" (True exactly for a truncation,
    which SB3 bootstraps from the value of its "terminal_observation"), and where an episode
    ended "terminal_observation", "is_success" and "episode" = {"r", "l", "t"} as SB3's Monitor
    writes it (t: seconds since the view was made), which SB3 logs. seed(s) takes effect at the
    next reset, as in SB3's VecEnvs (env.py draws all envs from one generator: s seeds it). The
    one batched env is every index's for get_attr, set_attr and env_method (called once)."""
    from stable_baselines3.common.vec_env import VecEnv

    class AmphibiousSB3VecEnv(VecEnv):
        def __init__(self):
            self.env = e = AmphibiousEnv(env_id, num_envs, seed, task, **overrides)
            e.render_mode, self.t_start = (
                None,
                time.time(),
            )  # SB3 asks every env for its render mode: none here
            super().__init__(e.num_envs, *boxes(e))

        def reset(self):
            obs, _ = self.env.reset(self._seeds[0])
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions):
            self.actions = actions

        def step_wait(self):
            obs, r, terminated, truncated, info = self.env.step(self.actions)
            fin, t = info["final"], round(time.time() - self.t_start, 6)
            infos = [{"TimeLimit.truncated": bool(cut)} for cut in truncated]
            for i in np.flatnonzero(info["done"]):
                infos[i].update(
                    terminal_observation=info["final_obs"][i],
                    is_success=bool(fin["success"][i]),
                    episode={
                        "r": round(float(fin["return"][i]), 6),
                        "l": int(fin["steps"][i]),
                        "t": t,
                    },
                )
            return obs, r, info["done"], infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None):
            setattr(self.env, attr_name, value)

        def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
            out = getattr(self.env, method_name)(*method_args, **method_kwargs)
            return [out for _ in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

    return AmphibiousSB3VecEnv()


def sb3_ppo(cfg):
    """Stable-Baselines3's PPO on sb3_vec_env with an ippo.Config's settings, for `python -m
    experiments bench --sb3`: its task, maps, seed, threads, num_envs, rollout (n_steps),
    minibatch, epochs, learning rate, gamma (also the env's shaping discount), GAE lambda, clip
    range, entropy and value weights, gradient clip and advantage normalisation. Networks of the
    kit's widths with ReLU: the policy FC hidden, FC hidden, FC head (the kit's feed-forward
    actor, but one head: SB3's log std is a parameter, the kit's a second head of head units),
    the value FC hidden, FC hidden. Rewards are not scaled (the kit's reward_scale does not
    change the work)."""
    import torch
    from stable_baselines3 import PPO

    from ippo import training_maps

    torch.set_num_threads(cfg.threads)
    maps = training_maps(cfg)
    venv = sb3_vec_env(
        cfg.env,
        cfg.num_envs,
        cfg.seed,
        cfg.task,
        maps=maps,
        gamma=cfg.gamma,
        max_steps=cfg.max_steps,
    )
    return PPO(
        "MlpPolicy",
        venv,
        n_steps=cfg.rollout,
        batch_size=cfg.minibatch,
        n_epochs=cfg.epochs,
        learning_rate=cfg.lr,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_eps,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm,
        normalize_advantage=cfg.norm_adv,
        policy_kwargs=dict(
            net_arch=dict(pi=[cfg.hidden, cfg.hidden, cfg.head], vf=[cfg.hidden, cfg.hidden]),
            activation_fn=torch.nn.ReLU,
        ),
        seed=cfg.seed,
        device="cpu",
        verbose=0,
    )


def sb3_ppo_speed(cfg, steps):
    """Env steps per second of sb3_ppo(cfg) trained for steps env steps (learn alone timed)."""
    model = sb3_ppo(cfg)
    t = time.perf_counter()
    model.learn(steps)
    return model.num_timesteps / (time.perf_counter() - t)
