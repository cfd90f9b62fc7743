"""The training env's two SB3 wrappers, ``VecFrameStack`` and ``VecNormalize``, with SB3's floats
in fewer numpy calls.

At the fast headline recipe's 128 worlds, a rollout step of ``VecNormalize(VecFrameStack(env))``
spent ~0.2 ms (about 15 % of the step, policy included) in the wrappers' Python: ``np.roll`` of
the stack, ``np.mean`` / ``np.var`` through numpy's Python helpers, a dozen small-array ops of
the running statistics, and a Python loop over every world's done flag in each. The two
subclasses here step through that work as SB3 does it, in the same order and the same float
types, so observations, rewards, infos and statistics are SB3's bit for bit
(``tests/test_lean_vec.py`` runs both side by side). Only the plain case takes the lean path: a
1-D ``Box`` observation (stacked on its last axis) and ``VecNormalize`` in training mode over
all of it; anything else is SB3's own code.

A :class:`LeanVecNormalize` saves as a plain ``VecNormalize``: ``save`` (what checkpoints call)
writes the bytes SB3's would, and any other pickle or copy is of the plain class, so the
statistics a run saves load without this package.
"""

from __future__ import annotations

import warnings

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

from splitflyer_env._jit import jit

__all__ = ["LeanVecFrameStack", "LeanVecNormalize", "as_lean", "lean_applies"]


def lean_applies(space) -> bool:
    """Whether the lean wrappers take an env of this observation space (a 1-D float32 ``Box``)."""
    return isinstance(space, spaces.Box) and len(space.shape) == 1 and space.dtype == np.float32


def _rows(obs, num_envs: int, width: int) -> bool:
    """Whether ``obs`` is what the lean paths take: C-contiguous float32 ``(num_envs, width)``
    (any other array goes through SB3's own code)."""
    return (isinstance(obs, np.ndarray) and obs.dtype == np.float32 and obs.shape == (num_envs, width)
            and obs.flags.c_contiguous)


class LeanVecFrameStack(VecFrameStack):
    """``VecFrameStack`` of a 1-D float32 ``Box`` observation whose ``step_wait`` shifts the
    stack into a new array by slicing instead of ``np.roll`` and visits only the worlds that
    ended. What SB3's ``StackedObservations.update`` gives: an ended world's terminal observation
    is its last ``n_stack - 1`` frames and the final one, and its stack is zeros and the first
    observation of its next episode."""

    def __init__(self, venv, n_stack: int):
        if not lean_applies(venv.observation_space):
            raise ValueError(f"LeanVecFrameStack needs a 1-D float32 Box observation space, got "
                             f"{venv.observation_space} (use SB3's VecFrameStack)")
        super().__init__(venv, n_stack)

    def step_wait(self):
        observations, rewards, dones, infos = self.venv.step_wait()
        st = self.stacked_obs
        prev = st.stacked_obs
        k = self.venv.observation_space.shape[0]
        if not _rows(observations, self.num_envs, k):
            observations, infos = st.update(observations, dones, infos)
            return observations, rewards, dones, infos
        new = np.empty_like(prev)  # a new array each step, as np.roll gives: arrays returned before stay
        new[:, :-k] = prev[:, k:]
        for i in np.flatnonzero(dones).tolist():
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = np.concatenate((new[i, :-k], infos[i]["terminal_observation"]))
            else:
                warnings.warn("VecFrameStack wrapping a VecEnv without terminal_observation info", stacklevel=2)  # SB3
            new[i, :-k] = 0
        new[:, -k:] = observations
        st.stacked_obs = new
        return new, rewards, dones, infos


@jit()
def _update_normalize(obs, mean, var, count, epsilon, clip_obs, new_mean, new_var, out):
    """``RunningMeanStd.update(obs)`` then ``VecNormalize._normalize_obs(obs)`` cast to float32,
    numpy's operations in numpy's order and types: ``np.mean`` / ``np.var`` of a float32
    ``(n, d)`` array along axis 0 sum the rows in order in float32 and divide in float64 (an
    ``intp`` count), rounded to float32; the moments combine in float64 except ``var * n``
    (float32 times a Python int stays float32). The new statistics go to ``new_mean`` /
    ``new_var``, allocated by the caller (numpy's own float64 dtype object: a numba-made array
    carries another, and a pickle of it then has other bytes); returns the new count."""
    n, d = obs.shape
    fn = np.float32(n)
    # rows in the outer loop, as numpy's axis-0 reduction runs (and each row's adds vectorise)
    s = obs[0].copy()
    for i in range(1, n):
        for j in range(d):
            s[j] += obs[i, j]
    mean32 = np.empty(d, np.float32)
    for j in range(d):
        mean32[j] = np.float32(np.float64(s[j]) / n)
    for j in range(d):
        x = obs[0, j] - mean32[j]
        s[j] = x * x
    for i in range(1, n):
        for j in range(d):
            x = obs[i, j] - mean32[j]
            s[j] += x * x
    tot = count + n
    scale = np.empty(d)
    for j in range(d):
        var32 = np.float32(np.float64(s[j]) / n)
        delta = np.float64(mean32[j]) - mean[j]
        new_mean[j] = mean[j] + delta * n / tot
        m_2 = var[j] * count + np.float64(var32 * fn) + delta * delta * count * n / (count + n)
        new_var[j] = m_2 / (count + n)
        scale[j] = np.sqrt(new_var[j] + epsilon)
    for i in range(n):
        for j in range(d):
            v = (np.float64(obs[i, j]) - new_mean[j]) / scale[j]
            if v < -clip_obs:  # np.clip: a NaN stays NaN
                v = -clip_obs
            if v > clip_obs:
                v = clip_obs
            out[i, j] = np.float32(v)
    return n + count


class LeanVecNormalize(VecNormalize):
    """``VecNormalize`` of a 1-D float32 ``Box`` observation whose training ``step_wait``
    updates the observation statistics and normalises the observations in one compiled pass
    (:func:`_update_normalize`); rewards, returns and terminal observations go through SB3's own
    methods, and out of training mode (or with ``norm_obs`` off) the whole step is SB3's. Pickles
    (and copies) as a plain ``VecNormalize``."""

    def __init__(self, venv, *args, **kwargs):
        if not lean_applies(venv.observation_space):
            raise ValueError(f"LeanVecNormalize needs a 1-D float32 Box observation space, got "
                             f"{venv.observation_space} (use SB3's VecNormalize)")
        super().__init__(venv, *args, **kwargs)

    def step_wait(self):
        if not (self.training and self.norm_obs):
            return super().step_wait()
        obs, rewards, dones, infos = self.venv.step_wait()
        self.old_obs = obs
        self.old_reward = rewards
        rms = self.obs_rms
        if _rows(obs, self.num_envs, self.observation_space.shape[0]):
            out = np.empty(obs.shape, np.float32)
            mean, var = np.empty(obs.shape[1]), np.empty(obs.shape[1])  # new arrays, as SB3's update makes
            rms.count = _update_normalize(obs, rms.mean, rms.var, float(rms.count), float(self.epsilon),
                                          float(self.clip_obs), mean, var, out)
            rms.mean, rms.var = mean, var
        else:  # SB3's own two calls
            rms.update(obs)
            out = self.normalize_obs(obs)
        self._update_reward(rewards)
        rewards = self.normalize_reward(rewards)
        for i in np.flatnonzero(dones).tolist():
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = self.normalize_obs(infos[i]["terminal_observation"])
        self.returns[dones] = 0
        return out, rewards, dones, infos

    def save(self, save_path) -> None:
        """SB3's ``save`` (checkpoints call it) as the plain class: the same pickle bytes SB3 writes."""
        self.__class__ = VecNormalize
        try:
            VecNormalize.save(self, save_path)
        finally:
            self.__class__ = LeanVecNormalize

    def __reduce_ex__(self, protocol):
        # any other pickle or copy as a plain VecNormalize (its __getstate__ drops the env): loads without train
        return object.__new__, (VecNormalize,), self.__getstate__()


def as_lean(vn: VecNormalize) -> LeanVecNormalize:
    """A loaded ``VecNormalize`` (``VecNormalize.load`` unpickles the plain class) given the lean
    step: the same object and state, its class swapped (the subclass adds no state)."""
    if not isinstance(vn, VecNormalize):
        raise ValueError(f"as_lean needs a VecNormalize, got {type(vn).__name__}")
    if not lean_applies(vn.observation_space):
        return vn
    vn.__class__ = LeanVecNormalize
    return vn
