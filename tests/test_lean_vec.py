"""``train.lean_vec``: the training env's VecFrameStack and VecNormalize give SB3's own arrays bit
for bit (observations, rewards, terminal observations, running statistics), fall back to SB3's
code where they do not apply, and save plain SB3 statistics."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium import spaces  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack, VecNormalize  # noqa: E402

from train.lean_vec import LeanVecFrameStack, LeanVecNormalize, _update_normalize, as_lean  # noqa: E402


class _Stream(VecEnv):
    """Seeded float32 observations with large offsets and small spreads (the float32 sums round),
    random episode ends with a terminal observation, float32 rewards."""

    def __init__(self, n, dim=5, seed=0, p_done=0.05, terminal=True, dtype=np.float32):
        super().__init__(n, spaces.Box(-np.inf, np.inf, (dim,), np.float32), spaces.Box(-1, 1, (2,), np.float32))
        self.rng = np.random.default_rng(seed)
        self.offset = self.rng.normal(0.0, 50.0, dim)
        self.spread = 10.0 ** self.rng.uniform(-3, 1, dim)
        self.p_done, self.terminal, self.dtype = p_done, terminal, dtype

    def _obs(self):
        return (self.offset + self.spread * self.rng.standard_normal((self.num_envs, len(self.offset)))).astype(self.dtype)

    def reset(self):
        return self._obs()

    def step_async(self, actions):
        """Nothing to send: step_wait draws the step (the actions do not matter here)."""

    def step_wait(self):
        obs = self._obs()
        rewards = self.rng.normal(0.5, 2.0, self.num_envs).astype(np.float32)
        dones = self.rng.random(self.num_envs) < self.p_done
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            if self.terminal:
                infos[i]["terminal_observation"] = self._obs()[0]
        return obs, rewards, dones, infos

    def close(self):
        """Nothing to release."""

    def get_attr(self, attr_name, indices=None):
        return [None] * self.num_envs

    def set_attr(self, attr_name, value, indices=None):
        """No attributes to set (VecEnv's abstract method; the wrappers never call it)."""

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def _pair(n, n_stack=4, seed=0, **kw):
    sb3 = VecNormalize(VecFrameStack(_Stream(n, seed=seed, **kw), n_stack), gamma=0.995)
    lean = LeanVecNormalize(LeanVecFrameStack(_Stream(n, seed=seed, **kw), n_stack), gamma=0.995)
    return sb3, lean


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _run_side_by_side(sb3, lean, steps):
    assert _same(sb3.reset(), lean.reset())
    acts = np.zeros((sb3.num_envs, 2), np.float32)
    ended = 0
    for _ in range(steps):
        want, got = sb3.step(acts), lean.step(acts)
        for w, g in zip(want[:3], got[:3]):
            assert _same(w, g)
        for wi, gi in zip(want[3], got[3]):
            assert wi.keys() == gi.keys()
            if "terminal_observation" in wi:
                ended += 1
                assert _same(wi["terminal_observation"], gi["terminal_observation"])
        for a, b in ((sb3.obs_rms, lean.obs_rms), (sb3.ret_rms, lean.ret_rms)):
            assert _same(a.mean, b.mean) and _same(a.var, b.var) and a.count == b.count
            assert type(a.count) is type(b.count) and type(a.mean) is type(b.mean)
            # numpy's own dtype object (a numba-made array carries another: a pickle's bytes would differ)
            assert np.asarray(b.mean).dtype is np.asarray(a.mean).dtype
        assert _same(sb3.returns, lean.returns) and _same(sb3.old_obs, lean.old_obs)
        if isinstance(sb3.venv, VecFrameStack):
            assert _same(sb3.venv.stacked_obs.stacked_obs, lean.venv.stacked_obs.stacked_obs)
    return ended


@pytest.mark.parametrize("n, n_stack", [(1, 4), (3, 1), (128, 4), (257, 2)])
def test_lean_wrappers_are_sb3s_bit_for_bit(n, n_stack):
    sb3, lean = _pair(n, n_stack, seed=n)
    ended = _run_side_by_side(sb3, lean, 150)
    assert ended > 0  # the episode-end paths ran
    assert np.abs(lean.obs_rms.mean).max() > 1.0  # the offsets: the float32 sums do round


def test_lean_moments_are_not_a_float64_mean():
    """Negative control: the same statistics computed from float64 moments (what a plainer
    kernel would do) come out different bytes, so the test above can tell the orders apart."""
    env = _Stream(128, dim=26, seed=3)
    obs = env.reset()
    mean, var, count = np.zeros(26), np.ones(26), 1e-4
    out = np.empty_like(obs)
    got_mean, got_var = np.empty(26), np.empty(26)
    _update_normalize(obs, mean, var, count, 1e-8, 10.0, got_mean, got_var, out)
    f64 = obs.astype(np.float64)
    delta = f64.mean(axis=0) - mean
    plain_mean = mean + delta * 128 / (count + 128)
    plain_var = (var * count + f64.var(axis=0) * 128 + delta ** 2 * count * 128 / (count + 128)) / (count + 128)
    assert np.allclose(plain_mean, got_mean, rtol=1e-6) and np.allclose(plain_var, got_var, rtol=1e-4)
    assert not _same(plain_mean, got_mean) and not _same(plain_var, got_var)


def test_out_of_training_and_without_obs_norm_is_sb3s():
    sb3, lean = _pair(16, seed=5)
    _run_side_by_side(sb3, lean, 20)
    sb3.training = lean.training = False
    _run_side_by_side(sb3, lean, 20)
    sb3, lean = _pair(16, seed=6)
    sb3.norm_obs = lean.norm_obs = False
    _run_side_by_side(sb3, lean, 20)


def test_off_type_observations_take_sb3s_code():
    """A wrapped env that sends float64 rows (against its float32 space) gets SB3's own handling."""
    sb3, lean = _pair(8, seed=9, dtype=np.float64)  # the frame stack's fallback
    _run_side_by_side(sb3, lean, 30)
    sb3 = VecNormalize(_Stream(8, seed=9, dtype=np.float64))  # the normaliser's
    lean = LeanVecNormalize(_Stream(8, seed=9, dtype=np.float64))
    _run_side_by_side(sb3, lean, 30)


def test_missing_terminal_observation_warns_as_sb3():
    sb3, lean = _pair(32, seed=11, p_done=0.5, terminal=False)
    sb3.reset(), lean.reset()
    acts = np.zeros((32, 2), np.float32)
    with pytest.warns(UserWarning, match="without terminal_observation") as w_sb3:
        want = sb3.step(acts)
    with pytest.warns(UserWarning, match="without terminal_observation") as w_lean:
        got = lean.step(acts)
    assert len(w_sb3) == len(w_lean) and _same(want[0], got[0])


def test_only_flat_float32_boxes():
    class Image(_Stream):
        def __init__(self):
            super().__init__(2)
            self.observation_space = spaces.Box(0, 255, (8, 8, 3), np.uint8)

    with pytest.raises(ValueError, match="1-D float32 Box"):
        LeanVecFrameStack(Image(), 4)
    with pytest.raises(ValueError, match="1-D float32 Box"):
        LeanVecNormalize(Image())


def test_saved_statistics_are_a_plain_vecnormalize(tmp_path):
    sb3, lean = _pair(16, seed=13)
    _run_side_by_side(sb3, lean, 10)
    lean.save(tmp_path / "vn.pkl")
    sb3.save(tmp_path / "sb3.pkl")
    raw = pickle.loads((tmp_path / "vn.pkl").read_bytes())
    assert type(raw) is VecNormalize and type(lean) is LeanVecNormalize  # no train.lean_vec needed to load it
    # the bytes SB3 writes for the same statistics (the wrapped envs' names are not in the pickle)
    assert (tmp_path / "vn.pkl").read_bytes() == (tmp_path / "sb3.pkl").read_bytes()
    assert type(pickle.loads(pickle.dumps(lean))) is VecNormalize  # any other pickle too
    loaded = VecNormalize.load(str(tmp_path / "vn.pkl"), LeanVecFrameStack(_Stream(16, seed=13), 4))
    assert type(loaded) is VecNormalize
    assert _same(loaded.obs_rms.mean, lean.obs_rms.mean) and _same(loaded.ret_rms.var, lean.ret_rms.var)
    # resumed training takes the lean step again, on the same object
    resumed = as_lean(loaded)
    assert resumed is loaded and type(resumed) is LeanVecNormalize
    with pytest.raises(ValueError, match="VecNormalize"):
        as_lean(VecFrameStack(_Stream(2), 2))


def test_training_env_uses_the_lean_wrappers():
    from train.common import REPO, make_env, wrap_normalize
    from train.config import load

    cfg = load(REPO / "train" / "configs" / "bicopter_residual_acceleration_ppo_fast.toml", ["num_envs=4"])
    venv = wrap_normalize(cfg, make_env(cfg, seed=0))
    try:
        assert type(venv) is LeanVecNormalize and type(venv.venv) is LeanVecFrameStack
    finally:
        venv.close()
