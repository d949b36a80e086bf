# The paper's LIBERO-10 study (docs/method.md §4-§6, paper hyperparameters) with SmolVLA
# members, for a GPU host with many CPU workers: R = 15, n_e = 5, lambda = 0.5, M = 2, 4,000
# fine-tuning steps of batch 32 per round, 30 evaluation rollouts per task, 3 seeds.
# Demonstrations come from the scripted LIBERO experts, so the targets are the LIBERO-10 tasks
# whose expert works (TARGETS below, measured in docs/experts.md on all 50 init states:
# libero_10/0 49/50, libero_10/1 45/50, libero_10/7 50/50; collection retries a failed expert
# with a fresh seed); the other seven tasks need primitives the experts lack.
#
# Members: both start from one local LeRobot SmolVLA checkpoint (policy.checkpoint; nothing is
# downloaded at run time) and are fine-tuned on D_pre with their own seeds, then every round
# warm-started and fine-tuned on the replay mixture (uqvla.controller.smolvla_policy). The
# checkpoint must read LeRobot's LIBERO features (observation.images.image / image2, 8-D
# state, 7-D actions): e.g. a SmolVLA fine-tuned with LeRobot on its LIBERO datasets, fetched
# beforehand with its SmolVLM2 backbone (in the local Hugging Face cache or <checkpoint>/vlm).
# lerobot/smolvla_base itself reads other cameras and a 6-D state: fine-tune it on LIBERO
# first. `uqvla run` checks all this before any simulation and names what is missing.
#
#   export UQVLA_SMOLVLA_CHECKPOINT=/path/to/smolvla_libero   # a local checkpoint folder
#   uqvla run configs/paper.yaml --out runs/paper             # on the GPU host, sim extra
#
# Expected cost there. Nothing below was measured on a GPU (no GPU host was available); the
# counts are exact, the unit costs are estimates:
# - fine-tuning: 3 seeds x 2 members x 4,000 pretraining steps + 15 rounds x 5 arms x 3 seeds
#   x 2 members x 4,000 steps = 1.82 M SmolVLA steps of batch 32 (the pretraining steps are
#   our choice: the paper does not say). Assumed ~0.4 s per step on
#   one A100/H100-class GPU (LeRobot's SmolVLA guide quotes ~4 h for 20k steps of batch 64 on
#   an A100, action expert only as here) -> ~200 GPU-hours: ~8 days on one GPU, ~1 day with
#   the members as Ray jobs on 8 GPUs (executor.kind: ray, gpus_per_member: 1).
# - rollouts: (1 + 15 rounds x 5 arms) x 3 seeds = 228 evaluations x T target tasks x 30,
#   plus 3 x T x (10 + 30) failure rollouts = 6,960 T rollouts of <= 520 steps, re-planned
#   every 10 steps (~30 act calls each): ~209k T act calls of VFD
#   with M = 2, B = 5, N_s = 10 on the embedded service's GPU (service.device: cuda); at an
#   assumed ~0.1 s per observation in batches of up to 32 (bench/gpu_smolvla.sh measures it)
#   ~6 T GPU-hours; physics and two 256 px renders at decisions ~8 s per rollout on a quiet
#   core (docs/benchmarks.md's unit costs) -> ~16 T worker-hours, ~T hours on 16 workers.
# - demonstrations (D_pre 15 + 1,125 queried, every step rendered) and pool scoring: < 2 h.
# For T = 3: ~220 GPU-hours, i.e. ~9 days on one GPU host, ~2 days with 8 GPUs (training
# spread over 8, serving on the one embedded service's GPU).
name: paper
experiments: [active, calibration, failure]
suite: libero
target_tasks: [libero_10/0, libero_10/1, libero_10/7]  # TARGETS
pretrain_tasks: []
pretrain_demos_per_task: 0
pretrain_target_demos_per_task: 5
pool_size_per_task: 5
arms:
  - {name: random, strategy: random, estimator: vfd, tau: 0}
  - {name: diversity, strategy: diversity, estimator: vfd, tau: 0}
  - {name: save-vfd, strategy: save, estimator: vfd, tau: 2.5}
  - {name: save-gu, strategy: save, estimator: gu, tau: 1.0}
  - {name: save-action_l2, strategy: save, estimator: action_l2, tau: 1.5}
rounds: 15
queries_per_round: 5
members: 2
seeds: [0, 1, 2]
# kind smolvla: chunk, cameras and sizes are the checkpoint's own ($VARS are expanded)
policy: {kind: smolvla, checkpoint: "${UQVLA_SMOLVLA_CHECKPOINT}"}
# lr 1e-4: SmolVLA's own fine-tuning rate (LeRobot's optimizer_lr)
training: {pretrain_steps: 4000, finetune_steps: 4000, batch_size: 32, lr: 1.0e-4, warmup_steps: 200, lam: 0.5}
evaluation: {rollouts_per_task: 30, max_steps: 520, execute_steps: 10}
# 50 stored init states per LIBERO task: pool 5 + evaluation 30 + D_pre 5 leave 10 fresh states
# for calibration, so N = 10 successes must come from at most 10 tries there.
# RND-OE is fitted on the default policy's encodings: not available for SmolVLA members
failure: {calibration_successes: 10, calibration_max_rollouts: 10, test_rollouts_per_task: 30, estimators: [vfd, gu, action_l2, ace, decu, stac]}
service: {address: embedded, num_samples: 5, num_steps: 10, max_batch: 32, device: cuda}
# camera_size: the image size in the checkpoint's config.json (SmolVLA resizes with padding);
# gpus_per_member > 0: members train on CUDA (locally both share the one GPU)
executor: {kind: local, workers: 16, camera_size: 256, gpus_per_member: 1}
