# The CPU-scale study, sized to rank methods within 120 min on 2 cores: all 10 tabletop target
# tasks (5 skills x 2), a low-dim policy (state + object features + language; no cameras, so
# nothing is rendered), R = 3 rounds of n_e = 5 demonstrations, all 5 arms (Random, Diversity,
# SAVE with VFD, GU and Action-L2), 3 seeds, 4 evaluation rollouts per task per evaluation
# (40 per evaluation, 120 per arm and round over the seeds).
#
# Sized from measured per-stage costs (docs/benchmarks.md, bench/study.py on the quiet machine,
# after the throughput work): a policy rollout costs ~3.5 core-s (physics ~10.7 ms per control
# step x ~190 steps, plus the service's act+VFD); fine-tuning both members 800 steps ~20 core-s;
# 5 demos ~6 core-s; pretraining 2 members x 8000 steps ~200 core-s per seed.
#   active: 3 seeds x (1 + 5 arms x 3 rounds) x 40 rollouts x 3.5 core-s  = 6,720 core-s
#   fine-tune + collect: 45 runs-rounds x 26 core-s                      = 1,170
#   pretraining 3 x 200 + D_pre 98 demos x 1.2                           =   720
#   failure: per seed ~90 calibration (N = 3 successes, <= 12 tries) + 40 test rollouts,
#     all 5 estimators per decision (~4.5 core-s) x 3 seeds              ~ 1,750
#   total ~10,300 core-s on 2 cores at ~85 % use                         ~ 100 min
# Measured on the 2026-12-24 machine (AMD EPYC 2.0 GHz, 2 cores; docs/benchmarks.md, "The resized
# study"): the 3 seeds took 3 h 40 min wall with both cores busy, not 100 min; a seed took 52-91
# min as the shared VM's speed varied (physics 15-38 ms per control step for the same rollouts).
# After the study-loop throughput work, on the faster 2026-12-25 machine (physics 7.7 ms per
# step): 1 h 04 min wall, 6,736 CPU s, 18-23 min per seed.
# What the budget does not buy, said plainly: the issue aimed at >= 16 evaluation rollouts per
# task and N = 10 calibration successes; at ~3.5 core-s per rollout that study is ~6 h here. The
# findings therefore read most comparisons as "not resolved at this size", with intervals.
#
# Init states per task (50 stored): pool 8 + evaluation/failure test 4 + D_pre target 1 + failure
# calibration 12 = 25. Changing any value here changes config.json,
# i.e. starts a new study.
name: small
experiments: [active, calibration, failure]
suite: tabletop
target_tasks:
  - tabletop/lift_red_cube
  - tabletop/lift_can
  - tabletop/red_cube_in_bin
  - tabletop/can_in_bin
  - tabletop/stack_red_on_green
  - tabletop/stack_blue_on_red
  - tabletop/push_green_to_square
  - tabletop/push_blue_to_square
  - tabletop/red_cube_on_plate
  - tabletop/can_on_plate
pretrain_tasks:
  - tabletop/lift_green_cube
  - tabletop/lift_blue_cube
  - tabletop/green_cube_in_bin
  - tabletop/blue_cube_in_bin
  - tabletop/stack_green_on_blue
  - tabletop/stack_red_on_blue
  - tabletop/push_red_to_square
  - tabletop/green_cube_on_plate
  - tabletop/blue_cube_on_plate
  - tabletop/red_cube_on_square
  - tabletop/can_on_square
pretrain_demos_per_task: 8
pretrain_target_demos_per_task: 1
pool_size_per_task: 8
arms:
  - {name: random, strategy: random, estimator: vfd, tau: 0}
  - {name: diversity, strategy: diversity, estimator: vfd, tau: 0}
  - {name: save-vfd, strategy: save, estimator: vfd, tau: 2.5}
  - {name: save-gu, strategy: save, estimator: gu, tau: 1.0}
  - {name: save-action_l2, strategy: save, estimator: action_l2, tau: 1.5}
rounds: 3
queries_per_round: 5
members: 2
seeds: [0, 1, 2]
calibration_estimators: [vfd, gu, action_l2, ace, decu]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
# threads: 1 is faster than 2 on a CPU shared with other work (docs/benchmarks.md, Controller).
training: {pretrain_steps: 8000, finetune_steps: 800, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 4, execute_steps: 8}
failure: {calibration_successes: 3, calibration_max_rollouts: 12, test_rollouts_per_task: 4}
service: {address: embedded, num_samples: 5, num_steps: 10}
# envs_per_worker stays 1: with 10 tasks, K lockstep slots per worker need 10 x K cached envs.
# When this was sized the cache held 6 envs of any kind and rebuilt one for most episodes; its
# low-dim budget (24) now holds K = 2, but the study was measured with K = 1, and overlapped
# arms keep both cores busy.
executor: {kind: local, workers: 2, camera_size: 64, overlap_arms: true}
