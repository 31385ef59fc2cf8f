# Archives for benchmarks/intrinsic_reward.py --part accuracy (issue 14): real states of trained policies
# on Navigation2D (4 landmarks), every-step log-form SIPO-RBF, 4 stacked agent positions (d = 8, min-max
# normalized as in training), 3 policies, 2000 archived episodes each (~30k states per archive).
#   OMP_NUM_THREADS=1 rllib-sipo train file benchmarks/archives_navigation.yaml --storage-path /tmp/sipo-bench --num-cpus 1
# Not tuned for landmark discovery (see tuned_examples/navigation_4_rbf.yaml for that): short training,
# small alpha, so that the archives hold the states of ordinary, partly trained policies.
archives-navigation:
  run: SIPO
  env: Navigation2D
  stop:
    num_env_steps_sampled_lifetime: 40000
  config:
    env_config:
      num_landmarks: 4
    seed: 0
    num_env_runners: 0
    num_envs_per_env_runner: 32
    model_config:
      fcnet_hiddens: [64, 64]
    train_batch_size_per_learner: 4000
    minibatch_size: 500
    num_epochs: 10
    lr: 0.0003
    gamma: 0.997
    diversity_measure: rbf
    rbf_reward_form: log
    intrinsic_reward_at: every_step
    diversity_features: [0, 1]
    state_stack: 4
    delta: 5.0
    alpha: 0.01
  sipo:
    num_policies: 3
    archive_episodes: 2000
    archive_explore: true
    archive_keep_observations: false
