# Ablation: VFD and success under the suite's instruction paraphrases vs the canonical
# instruction (the paper's language_variation, docs/method.md "Ablations"). The tabletop suite
# gives every task its canonical instruction and 4 paraphrases (uqvla_sim/envs/tabletop/
# tasks.py, TaskSpec.instructions: index 0 canonical, 1-4 paraphrases). After R rounds of
# Random acquisition (trained and evaluated on the canonical words, as the paper's pi_15), the
# final policy is rolled out from the evaluation states under each variant (the same rollout
# seeds, so variants differ only by the words), and the pool's initial observations are
# scored by VFD with the instruction replaced. Report: success and VFD per variant, every
# paraphrase paired with the canonical one by seed and task, and the language calibration
# (-Spearman across the variants of VFD against success, per task).
# The same run gives the calibration table (Random arm, rounds 0..R) a Laplace row: every
# round's member 0 gets a last-layer Laplace fit on the data it was trained on, and K = 2
# posterior samples (the same number of network passes as the two members) score the same pool
# candidates as "laplace:vfd", paired with the two-member VFD (docs/method.md "Laplace").
#
# Cost, from the per-stage costs in configs/small.yaml's header (docs/benchmarks.md: a rollout
# ~3.5 core-s incl. act + VFD, fine-tuning 2 members ~20 core-s, collecting 5 demos ~6 core-s,
# pretraining 2 members ~200 core-s):
#   pretraining: 2 seeds x 200 + D_pre 98 demos x 1.2                    =   518 core-s
#   evaluation: 2 seeds x (1 + 2 rounds) x 10 tasks x 3 rollouts x 3.5   =   630
#   fine-tune + collect: 2 seeds x 2 rounds x 26                         =   104
#   paraphrases: 2 seeds x 5 variants x 10 tasks x 3 rollouts x 3.5      = 1,050
#   pool scoring: 2 seeds x 5 variants x 80 candidates x ~8 ms           ~    10
#   calibration: 6 pool scorings with every estimator + 6 Laplace fits   ~    60
#   total ~2,370 core-s on 2 idle cores at ~85 % use                     ~ 23 min
# (x 1.6, the small study's measured/estimated ratio on a shared machine: ~36 min.) Two seeds
# give 20 (seed, task) pairs per paraphrase; the three ablations together then fit the ~2 h
# a session has for them.
#
#   uqvla run configs/ablation_paraphrase.yaml --out runs/ablation_paraphrase
#   uqvla report runs/ablation_paraphrase --publish docs/ablation_paraphrase
name: ablation_paraphrase
experiments: [active, calibration, paraphrase]
calibration_laplace_samples: 2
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
rounds: 2
queries_per_round: 5
members: 2
seeds: [0, 1]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
training: {pretrain_steps: 8000, finetune_steps: 800, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 3, execute_steps: 8}
paraphrase: {arm: random, variants: [0, 1, 2, 3, 4], rollouts_per_task: 3}
service: {address: embedded, num_samples: 5, num_steps: 10}
executor: {kind: local, workers: 2, camera_size: 64}
