# README main job: 3 SIPO-RBF policies on Navigation2D with 3 landmarks, a few minutes on 2 CPU cores.
#   rllib-sipo train file tuned_examples/navigation_quick.yaml
# Policy 1 is plain PPO and reaches the nearest landmark; policies 2 and 3 must end their
# episodes more than sqrt(2 * sigma^2 * ln 10) ~ 0.43 away from every earlier policy's final states.
# Diversity: Eq. 7 as written ("paper" form RBF: -mean_x exp(-||s - x||^2 / 2 sigma^2), in [-1, 0], so
# delta < 0) of the episode's final agent position only (intrinsic_reward_at: episode_end, paper
# App. D.1), raw positions (the arena is already [-1, 1]^2), sigma^2 = rbf_variance_per_dim * 2 = 0.04.
# Multiplier settings from Table 10 (navigation): multiplier_lr 0.5, multiplier_max 10. delta = -0.1 asks that
# the mean kernel similarity of the final state to every earlier policy's final states stay below 0.1.
# Numbers: see the README ("Main job") for the wall time and summary table this file produced.
navigation-quick:
  run: SIPO
  env: Navigation2D
  stop:
    num_env_steps_sampled_lifetime: 40000
  checkpoint_config:
    checkpoint_frequency: 5
    num_to_keep: 2
  config:
    env_config:
      num_landmarks: 3
      max_episode_steps: 60
    seed: 0
    num_env_runners: 0
    train_batch_size_per_learner: 2000
    minibatch_size: 500
    num_epochs: 6
    lr: 0.0005
    gamma: 0.99
    model_config:
      fcnet_hiddens: [64, 64]
    diversity_measure: rbf
    rbf_reward_form: paper
    intrinsic_reward_at: episode_end
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    delta: -0.1
    alpha: 1.0
    multiplier_lr: 0.5
    multiplier_max: 10.0
  sipo:
    num_policies: 3
    archive_episodes: 20
    archive_explore: true
