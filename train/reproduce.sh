#!/usr/bin/env bash
# Retrain every run behind train/reports/README.md and regenerate the report (about 3 h on 2 cores with the comparison,
# two trials at a time; see the README, Training). Run from the repository root with the [train,sweep]
# extras installed. Existing finished runs in train/models/ are skipped by the sweep: move them away
# to retrain from scratch.
set -euo pipefail
python -m train.sweep --configs train/configs/quadcopter_residual_ppo.toml train/configs/quadcopter_scratch_ppo.toml \
    train/configs/quadcopter_residual_sac.toml train/configs/multiagent_residual_ppo.toml --seeds 0-4 --set progress_bar=false
python -m train.sweep --configs train/configs/bicopter_residual_ppo.toml --seeds 0-9 --set progress_bar=false
python -m train.sweep --configs train/configs/bicopter_residual_sac.toml train/configs/bicopter_scratch_ppo.toml \
    --seeds 0-4 --set progress_bar=false
python -m train.sweep --configs train/configs/bicopter_residual_acceleration_ppo.toml --seeds 0-9 --set progress_bar=false
python -m train.sweep --configs train/configs/quadcopter_residual_acceleration_ppo.toml --seeds 0-4 --set progress_bar=false
[ -f train/models/bicopter_tuned_baseline/gains.json ] || python -m train.tune_baseline --config train/configs/bicopter_residual_ppo.toml
[ -f train/models/quadcopter_tuned_baseline/gains.json ] || python -m train.tune_baseline --config train/configs/quadcopter_residual_ppo.toml
# the safe residual rows run on the tuned baselines' gains (baseline_gains in their configs): after the tuning
python -m train.sweep --configs train/configs/bicopter_safe_residual_ppo.toml --seeds 0-9 --set progress_bar=false
python -m train.sweep --configs train/configs/quadcopter_safe_residual_ppo.toml --seeds 0-4 --set progress_bar=false
python -m train.compare
