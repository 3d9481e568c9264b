"""gymnasium_env.py: env.py's AmphibiousEnv as a Gymnasium (1.1 or later) vector env, for
learners written against that API (CleanRL's loops, or Stable-Baselines3 through a VecEnv
wrapper). The only file that imports gymnasium: env.py and ippo.py run without it.

    from gymnasium_env import AmphibiousVectorEnv
    envs = AmphibiousVectorEnv(env_id=3, num_envs=16, seed=0)   # the learnable task; task="paper" for the paper's
"""
import time

import gymnasium as gym
import numpy as np

from env import AmphibiousEnv


class AmphibiousVectorEnv(gym.vector.VectorEnv):
    """AmphibiousEnv(env_id, num_envs, seed, task, **overrides) with Box spaces and same-step
    autoreset: a step returns a finished env's new first observation, and infos as
    SyncVectorEnv's in that mode, each key with its "_key" mask: "position" (N, 3); where an
    episode ended, "final_obs" (an object array, None elsewhere), "final_info" (env.py's
    info["final"], 0 elsewhere) and "episode" = {"r", "l", "t"} (return, length, seconds;
    also in final_info) as gymnasium.wrappers.vector.RecordEpisodeStatistics writes it. That
    wrapper is not needed (it refuses the key; before Gymnasium 1.4 it miscounts same-step
    autoreset)."""
    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, env_id=3, num_envs=16, seed=0, task="learnable", **overrides):
        self.env = e = AmphibiousEnv(env_id, num_envs, seed, task, **overrides)
        self.num_envs, self.started = e.num_envs, np.full(e.num_envs, time.perf_counter())
        self.single_observation_space = gym.spaces.Box(e.obs_low, e.obs_high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(e.act_low, e.act_high, dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, e.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, e.num_envs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs, info = self.env.reset(seed)
        self.started[:] = time.perf_counter()
        return obs, {"position": info["position"], "_position": np.ones(self.num_envs, bool)}

    def step(self, actions):
        obs, r, terminated, truncated, info = self.env.step(actions)
        done, fin, now = info["done"], info["final"], time.perf_counter()
        infos = {"position": info["position"], "_position": np.ones(self.num_envs, bool)}
        if done.any():
            episode = {"r": np.where(done, fin["return"], 0.0), "l": np.where(done, fin["steps"], 0).astype(int),
                       "t": np.where(done, np.round(now - self.started, 6), 0.0)}
            self.started[done] = now
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = info["final_obs"][i]
            final_info = dict({k: np.nan_to_num(v) for k, v in fin.items()}, **{"_" + k: done for k in fin})
            infos.update(final_obs=final_obs, _final_obs=done, final_info=dict(final_info, episode=episode, _episode=done),
                         _final_info=done, episode=episode, _episode=done)
        return obs, r, terminated, truncated, infos
