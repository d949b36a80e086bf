# Ablation: the tau sweep of SAVE with VFD over tau in {0, 1, 2.5, 5} (the paper's
# exploration / success Pareto figure, docs/method.md "Ablations"). Four SAVE-VFD arms that
# differ only in tau share each seed's pretrained ensemble, pool and evaluation states.
# Report: per arm the entropy (bits) of the task distribution Cat(w) each round sampled from
# (tau = 0: log2 10 = 3.32), the entropy of the tasks actually queried, the number of distinct
# tasks queried, and the final success, with intervals; neighbouring tau values paired by seed.
#
# Cost, from the per-stage costs in configs/small.yaml's header (docs/benchmarks.md: a rollout
# ~3.5 core-s incl. act + VFD, fine-tuning 2 members + collecting 5 demos ~26 core-s,
# pretraining 2 members ~200 core-s):
#   pretraining: 2 seeds x 200 + D_pre 98 demos x 1.2                    =   518 core-s
#   evaluation: 2 seeds x (1 + 4 arms x 3 rounds) x 10 tasks x 2 x 3.5   = 1,820
#   fine-tune + collect: 2 seeds x 4 arms x 3 rounds x 26                =   624
#   total ~2,960 core-s on 2 idle cores at ~85 % use                     ~ 29 min
# (x 1.6, the small study's measured/estimated ratio on a shared machine: ~46 min.) Two seeds
# and 2 evaluation rollouts per task keep it well within the hour: 4 arms x 3 rounds of
# evaluation dominate, and the sweep's main outputs (the entropies, the distinct tasks) need
# no rollouts at all.
#
#   uqvla run configs/ablation_tau.yaml --out runs/ablation_tau
#   uqvla report runs/ablation_tau --publish docs/ablation_tau
name: ablation_tau
experiments: [active]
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
  - {name: save-vfd-tau0, strategy: save, estimator: vfd, tau: 0}
  - {name: save-vfd-tau1, strategy: save, estimator: vfd, tau: 1.0}
  - {name: save-vfd-tau2.5, strategy: save, estimator: vfd, tau: 2.5}
  - {name: save-vfd-tau5, strategy: save, estimator: vfd, tau: 5.0}
rounds: 3
queries_per_round: 5
members: 2
seeds: [0, 1]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
training: {pretrain_steps: 8000, finetune_steps: 800, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 2, execute_steps: 8}
service: {address: embedded, num_samples: 5, num_steps: 10}
executor: {kind: local, workers: 2, camera_size: 64, overlap_arms: true}
