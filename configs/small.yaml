# The CPU-scale study: 6 target tasks, low-dim policy, R = 6 rounds of n_e = 3 demos, 2 seeds.
# Roughly a few CPU-hours on 2 cores (rendering dominates); not run in the tests.
name: small
experiments: [active, calibration, failure]
suite: tabletop
target_tasks:
  - tabletop/lift_red_cube
  - tabletop/lift_can
  - tabletop/red_cube_in_bin
  - tabletop/stack_red_on_green
  - tabletop/push_green_to_square
  - tabletop/red_cube_on_plate
pretrain_tasks:
  - tabletop/lift_green_cube
  - tabletop/lift_blue_cube
  - tabletop/green_cube_in_bin
  - tabletop/stack_green_on_blue
  - tabletop/push_red_to_square
  - tabletop/green_cube_on_plate
pretrain_demos_per_task: 10
pretrain_target_demos_per_task: 2
pool_size_per_task: 8
arms:
  - {name: random, strategy: random, estimator: vfd, tau: 0}
  - {name: save-vfd, strategy: save, estimator: vfd, tau: 2.5}
  - {name: save-gu, strategy: save, estimator: gu, tau: 1.0}
  - {name: save-action_l2, strategy: save, estimator: action_l2, tau: 1.5}
  - {name: diversity, strategy: diversity, estimator: vfd, tau: 0}
rounds: 6
queries_per_round: 3
members: 2
seeds: [0, 1]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 128, num_blocks: 2}
training: {pretrain_steps: 3000, finetune_steps: 800, batch_size: 32, warmup_steps: 50, lam: 0.5}
evaluation: {rollouts_per_task: 10, execute_steps: 8}
failure: {calibration_rollouts_per_task: 10, test_rollouts_per_task: 10}
service: {address: embedded, num_samples: 5, num_steps: 10}
executor: {kind: local, workers: 2, camera_size: 64}
