# The main job (`scripts/main.sh`): the smallest tabletop study whose pretrained policy succeeds
# on some target tasks and fails on others, so the report's calibration and failure-detection
# numbers are defined (both outcomes occur) and its plots have points, sized to finish within
# 10 minutes on 2 CPU cores from a fresh clone, setup included. The smoke config
# (configs/smoke.yaml) stays the tests' plumbing check; its policy succeeds 0 %.
#
# Tasks: three pick/lift skills with a spread of round-0 success in the small study (runs of
# configs/small.yaml, pretrained policy, seeds 0 / 1, 4 rollouts each): lift_can 1.00 / 1.00,
# lift_red_cube 0.50 / 0.50, can_in_bin 0.75 / 0.25. They are also the cheapest to roll out (200
# steps at most; 300 for in-bin). Pretraining keeps the small study's pretrain tasks of these
# skills (lift, in-bin; can_on_square for the can), 5 demos each, plus 1 per target task.
#
# Cost: D_pre 28 demos (published in batches, executor.demos_per_append), pretraining 2 x 3000
# steps, one round of 3 demonstrations per arm (Random and SAVE-VFD), 3 evaluations x 9
# rollouts, failure detection (N = 2 of at most 6 tries, 8 test rollouts per calibrated task).
# ACE is left out of the evaluation and failure estimators: its 32 samples were ~40 % of an
# evaluation act (108 ms with it, ~65 ms without). Rollouts are physics-bound here (85-90 % of
# a rollout's wall time is simulation), so the size of the job is counted in control steps.
#
# Measured: README.md ("What they cost") and docs/benchmarks.md ("The main job").
#
# Init states per task (50 stored): pool 4 + evaluation/failure test 10 + D_pre target 1 +
# failure calibration 6 = 21.
name: main
experiments: [active, calibration, failure]
suite: tabletop
target_tasks:
  - tabletop/lift_can
  - tabletop/lift_red_cube
  - tabletop/can_in_bin
pretrain_tasks:
  - tabletop/lift_green_cube
  - tabletop/lift_blue_cube
  - tabletop/green_cube_in_bin
  - tabletop/blue_cube_in_bin
  - tabletop/can_on_square
pretrain_demos_per_task: 5
pretrain_target_demos_per_task: 1
pool_size_per_task: 4
arms:
  - {name: random, strategy: random, estimator: vfd, tau: 0}
  - {name: save-vfd, strategy: save, estimator: vfd, tau: 2.5}
rounds: 1
queries_per_round: 3
members: 2
seeds: [0]
calibration_estimators: [vfd, gu, action_l2, decu]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
# threads: 1 is faster than 2 on a CPU shared with other work (docs/benchmarks.md, Controller).
training: {pretrain_steps: 3000, finetune_steps: 400, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 3, execute_steps: 8}
failure: {calibration_successes: 2, calibration_max_rollouts: 6, test_rollouts_per_task: 8, estimators: [vfd, gu, action_l2, decu, stac, rnd_oe]}
service: {address: embedded, num_samples: 5, num_steps: 10}
executor: {kind: local, workers: 2, camera_size: 64, overlap_arms: true}
