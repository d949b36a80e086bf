# The SAVE loop (pretrain, R rounds, calibration, failure detection) on real LIBERO tasks, sized
# for this 2-core machine. Every task here has a scripted expert at >= 80 % over the init states
# measured in docs/experts.md (tests/controller/test_controller_libero_configs.py checks it from
# docs/libero_experts.jsonl). Targets: four LIBERO-Object pick-and-place-into-basket tasks
# (0, 1, 2, 3) and two LIBERO-Spatial bowl-on-plate tasks; D_pre: the other LIBERO-Object /
# -Spatial tasks.
# Policy: the low-dim default policy on LIBERO's 8-D state + the poses of the first two BDDL
# objects of interest (object, target) + language; no cameras, so nothing is rendered.
#
# Estimated wall time here, from measured costs (docs/benchmarks.md): a LIBERO control step
# costs 19-43 ms of physics (2.0-3.5x the tabletop's 11 ms), a build 3-21 s, and the `small`
# study (same sizes, 4 arms) took 99.6 min with rollouts ~60 % of it. With 3 arms (24 rounds
# instead of 32) and rollouts capped at 220 steps (the experts finish in 120-190):
#   D_pre 6 x 10 + 6 target demos at ~4 s each on 2 workers           ~  3 min
#   pretraining (8000 steps, 93 it/s)                                  ~  2 min
#   24 rounds x (collect 4 demos 12 s + fine-tune 52 s + eval 48 rollouts and pool scoring
#     ~150 s)                                                          ~ 86 min
#   calibration + failure rollouts (6 tasks x 14-32, ~6 s each, 2 w.)  ~  5-10 min
#   env builds (6-env LRU cache per worker; 12 tasks in D_pre)          ~  4 min
#   total                                                              ~ 100-105 min (<= 120)
# Measured (docs/study_libero/, issue 13): one run of this study on 2 cores shared with four
# developers' test suites took 94.9 min wall (139 min user CPU) after resuming from a first
# attempt that had finished D_pre and pretraining (~10 min) before a worker was OOM-killed.
# That run's second target, libero_object/1, was then measured on all 50 init states at 74 %
# (below the 80 % rule), and collection had dropped 5 of the run's 96 queries after 3 fresh
# expert seeds each (4 rounds collected 3 or 2 of 4), most of them on that task. The LIBERO
# expert has since been fixed (wait for the scene to rest, grips and clearances from the real
# collision shapes; docs/experts.md): libero_object/1 now reaches 50/50, so this config is the
# published run's again (docs/study_libero/config.json equals it). The published numbers come
# from demonstrations of the earlier expert; a rerun would collect them with the fixed one.
name: libero_small
experiments: [active, calibration, failure]
suite: libero
target_tasks:
  - libero_object/0
  - libero_object/1
  - libero_object/2
  - libero_object/3
  - libero_spatial/0
  - libero_spatial/1
pretrain_tasks:
  - libero_object/4
  - libero_object/5
  - libero_object/6
  - libero_object/7
  - libero_spatial/2
  - libero_spatial/3
pretrain_demos_per_task: 10
pretrain_target_demos_per_task: 1
pool_size_per_task: 8
arms:
  - {name: random, strategy: random, estimator: vfd, tau: 0}
  - {name: save-vfd, strategy: save, estimator: vfd, tau: 2.5}
  - {name: save-gu, strategy: save, estimator: gu, tau: 1.0}
rounds: 4
queries_per_round: 4
members: 2
seeds: [0, 1]
calibration_estimators: [vfd, gu, action_l2, ace, decu]
policy: {chunk_len: 16, cameras: [], context_dim: 64, hidden_dim: 256, num_blocks: 3}
training: {pretrain_steps: 8000, finetune_steps: 800, batch_size: 64, warmup_steps: 100, lam: 0.5, threads: 1}
evaluation: {rollouts_per_task: 8, max_steps: 220, execute_steps: 8}
# calibration: N = 6 successful rollouts per task from at most 24 fresh init states (50 stored per
# task: pool 8 + evaluation 8 + D_pre 1 + test 8 leave 25).
failure: {calibration_successes: 6, calibration_max_rollouts: 24, test_rollouts_per_task: 8}
service: {address: embedded, num_samples: 5, num_steps: 10}
executor: {kind: local, workers: 2, camera_size: 64, overlap_arms: true}
