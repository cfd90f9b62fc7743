"""Residual RL on the SplitFlyer envs (stable-baselines3 on the native vector envs).

Entry points (run from the repository root; see the README's Training section):

* ``python -m train.ppo --config train/configs/bicopter_residual_acceleration_ppo.toml`` -- PPO (a residual
  on the baseline's position loop, ``bicopter_residual_ppo.toml`` on its thrust and torque, or from scratch);
* ``python -m train.sac --config train/configs/bicopter_residual_sac.toml`` -- SAC;
* ``python -m train.multiagent --config train/configs/multiagent_residual_ppo.toml`` -- one shared
  residual PPO policy for the two module agents of ``splitflyer_v0`` through the mid-air split;
* ``python -m train.tune_baseline`` -- the best-tuned baseline (Optuna, same env-step budget as RL);
* ``python -m train.sweep`` -- seeds x configs on Ray Tune (local, or ``--address`` of a cluster);
* ``python -m train.compare`` -- the comparison report ``train/reports/README.md`` (``--quick``: CI smoke run);
* ``python -m train.throughput`` -- end-to-end PPO training throughput, env-steps/s, N x torch threads.

:mod:`train.config` is the typed configuration, :mod:`train.common` the shared training code.
"""
