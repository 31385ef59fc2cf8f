# A tiny Ray Tune sweep over delta and alpha: 2 x 2 = 4 samples, each a whole 2-policy population.
#   rllib-sipo train file tuned_examples/navigation_sweep.yaml
# Samples train one after another (--max-concurrent 4, or sipo: {max_concurrent: 4}: all four at once,
# each in its own Ray task, on a Ray with 4 CPUs) in <storage_path>/navigation-sweep/sample_<k>_<delta,alpha>/ and
# the sweep ends with a table (sweep.csv / sweep.md): delta, alpha, the return of every policy and
# the final D_j against every earlier archive. Rerunning the command resumes unfinished samples.
# The budgets are for a demonstration (a few minutes on 2 CPU cores), not for results; the settings
# otherwise follow navigation_quick.yaml (paper-form RBF on final positions, so delta < 0).
navigation-sweep:
  run: SIPO
  env: Navigation2D
  stop:
    num_env_steps_sampled_lifetime: 6000
  config:
    env_config:
      num_landmarks: 3
      max_episode_steps: 60
    seed: 0
    num_env_runners: 0
    train_batch_size_per_learner: 1000
    minibatch_size: 250
    num_epochs: 4
    lr: 0.0005
    model_config:
      fcnet_hiddens: [64, 64]
    diversity_measure: rbf
    rbf_reward_form: paper
    intrinsic_reward_at: episode_end
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    multiplier_lr: 0.5
    multiplier_max: 10.0
    delta: {grid_search: [-0.1, -0.3]}
    alpha: {grid_search: [0.5, 1.0]}
  sipo:
    num_policies: 2
    archive_episodes: 10
