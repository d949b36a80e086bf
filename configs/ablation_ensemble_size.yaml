# Ablation: calibration of VFD as a function of the ensemble size M in {2, 3, 4, 5} (the paper's
# ensemble_size_ablation, docs/method.md "Ablations"). One 5-member ensemble per seed is trained
# (pretraining and every round), and every round's pool is scored by its first M members
# ("m<M>:vfd" in the manifests). That is exactly the M-member ensemble the run would train:
# member i trains with seed `seed + i` whatever M is, the Random arm's picks do not depend on
# the scores, the evaluation rolls out member 0, and a candidate's noise for member j is the
# same draw for every M. So 5 member trainings per seed and round replace 2+3+4+5 = 14.
# Calibration as in Table 1: the Random arm, -Spearman / -Pearson across the 10 tasks per round
# (rounds 0..R), mean over rounds, intervals over seeds then rounds, every M paired with M = 2.
#
# Cost, from the per-stage costs in configs/small.yaml's header (docs/benchmarks.md: a rollout
# ~3.5 core-s, one member's 800 fine-tuning steps ~10 core-s, one member's 8000 pretraining
# steps ~100 core-s, a demo ~1.2 core-s in D_pre and ~1.2 in a round):
#   pretraining: 2 seeds x 5 members x 100 core-s                        = 1,000 core-s
#   D_pre: 11 x 8 + 10 x 1 = 98 demos x 1.2                              =   118
#   evaluation: 2 seeds x (1 + 3 rounds) x 10 tasks x 3 rollouts x 3.5   =   840
#   fine-tuning: 2 seeds x 3 rounds x 5 members x 10 core-s              =   300
#   collection: 2 seeds x 3 rounds x 5 demos x 1.2                       =    36
#   pool scoring, M = 2..5 in process: 8 versions x 80 candidates x
#     (2+3+4+5)/2 x ~7.5 ms                                              ~    35
#   total ~2,330 core-s on 2 idle cores at ~85 % use                     ~ 23 min
# The small study's real run took 1.6x its header's estimate (108 min for 2 seeds against
# ~67 min, on a shared machine); at that rate this is ~37 min. Two seeds (8 rounds of
# correlations per M) keep the three ablations within one session's ~2 h.
#
# Run and publish (after the run; the plots come with it):
#   uqvla run configs/ablation_ensemble_size.yaml --out runs/ablation_ensemble_size
#   uqvla report runs/ablation_ensemble_size --publish docs/ablation_ensemble_size
name: ablation_ensemble_size
experiments: [active, calibration]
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
rounds: 3
queries_per_round: 5
members: 5
calibration_ensemble_sizes: [2, 3, 4, 5]
seeds: [0, 1]
calibration_estimators: [vfd]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
training: {pretrain_steps: 8000, finetune_steps: 800, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 3, execute_steps: 8}
service: {address: embedded, num_samples: 5, num_steps: 10}
# 5 member processes share the 2 cores in training; rollouts use both workers
executor: {kind: local, workers: 2, camera_size: 64, training_workers: 2}
