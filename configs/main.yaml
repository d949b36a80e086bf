# The main job (`scripts/main.sh`): the smallest tabletop study whose pretrained policy succeeds
# on some target tasks and fails on others, so the report's calibration and failure-detection
# numbers are defined (both outcomes occur) and its plots have points. The smoke config
# (configs/smoke.yaml) stays the tests' plumbing check; its policy succeeds 0 %.
#
# Tasks, chosen from the small study's round-0 success (runs of configs/small.yaml, pretrained
# policy, seeds 0 / 1, 4 rollouts each) and its success over all rounds:
#   lift_can 1.00 / 1.00 (all rounds 0.96)   lift_red_cube 0.50 / 0.50 (0.60)
#   can_in_bin 0.75 / 0.25 (0.57)            stack_blue_on_red 0.25 / 0.25 (0.24)
# a spread of success for the correlation across tasks, and three tasks with both outcomes for
# failure detection (a task counts once its calibration reaches N successes and its test
# rollouts have >= 2 of each outcome). Pick/lift tasks are also the cheapest to roll out (200
# steps at most; 300 for in-bin/stack, 400 for push, which were left out). Pretraining keeps
# only the small study's pretrain tasks of these skills (lift, in-bin, stack; can_on_square for
# the can), 5 demos each; the policy and service settings are small.yaml's, with fewer steps.
#
# Cost: D_pre 39 demos (5 per pretrain task + 1 per target; published in batches of up to 8
# per append, executor.demos_per_append), pretraining 2 x 4000 steps, 5 evaluations x 12
# rollouts, fine-tuning and collection, failure (N = 2 of at most 6 tries, 10 test rollouts
# per calibrated task). ACE is left out of the evaluation and failure estimators: its 32
# samples were ~40 % of an evaluation act (108 ms with it, ~65 ms without).
# Measured on a fresh clone, `UQVLA_DEMO_EXIT=1 bash scripts/main.sh` under /usr/bin/time -v,
# nothing else running:
# - 2026-12-23 machine (AMD EPYC 2.0 GHz, AVX2; ~2.7x slower than the earlier one): 14 min 19 s
#   wall (setup ~3 min; the job 11 min 14 s: D_pre 1 min 57 s, pretraining 1 min 54 s, five
#   evaluations 31-49 s each, failure ~2.5 min), 1,293 s user + 67 s sys; again at the final
#   commit 15 min 32 s, the same numbers, the machine ~10 % slower (identical pretraining loops
#   104-110 s instead of 93-96 s). Before the one-forward physics step, the pyarrow table
#   loads, testing only calibrated tasks and dropping ACE: 23 min 54 s, with the same
#   numbers. Over the 10-min target;
# - earlier machine, before the fused optimizer and batched appends: 11 min 16 s (setup
#   3 min 45 s, the job 7 min 31 s).
#
# Numbers of the 2026-12-23 runs (1 seed, 4 tasks: noise, not a ranking): calibration
# -Spearman VFD -0.53 [-0.63, -0.32]; failure detection kept 3 tasks (30 test rollouts),
# VFD accuracy 0.83 [0.75, 0.92], TPR 0.89, TWA 0.74 (before the fused optimizer, twice:
# 0.82 [0.71, 0.92], TPR 0.89, TWA 0.73).
#
# Check that these tasks give defined numbers: the small study's own manifests and failure
# rollouts, reported over just these four tasks (`uqvla report` on a copy with target_tasks cut
# to them), give calibration -Spearman VFD -0.33 +- 0.47, GU 0.27, ACE 0.41 (2 seeds x 4 rounds;
# at 4 tasks the sign is not resolved) and failure detection VFD accuracy 0.88, TPR 1.00, TNR
# 0.75, DT 0.27, TWA 0.74 on 1-2 kept tasks per seed with 4 test rollouts (here: 10 per task).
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
  - tabletop/stack_blue_on_red
pretrain_tasks:
  - tabletop/lift_green_cube
  - tabletop/lift_blue_cube
  - tabletop/green_cube_in_bin
  - tabletop/blue_cube_in_bin
  - tabletop/stack_green_on_blue
  - tabletop/stack_red_on_blue
  - tabletop/can_on_square
pretrain_demos_per_task: 5
pretrain_target_demos_per_task: 1
pool_size_per_task: 4
arms:
  - {name: random, strategy: random, estimator: vfd, tau: 0}
  - {name: save-vfd, strategy: save, estimator: vfd, tau: 2.5}
rounds: 2
queries_per_round: 3
members: 2
seeds: [0]
calibration_estimators: [vfd, gu, action_l2, decu]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
# threads: 1 is faster than 2 on a CPU shared with other work (docs/benchmarks.md, Controller).
training: {pretrain_steps: 4000, finetune_steps: 400, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 3, execute_steps: 8}
failure: {calibration_successes: 2, calibration_max_rollouts: 6, test_rollouts_per_task: 10, estimators: [vfd, gu, action_l2, decu, stac, rnd_oe]}
service: {address: embedded, num_samples: 5, num_steps: 10}
executor: {kind: local, workers: 2, camera_size: 64, overlap_arms: true}
