# The filter ablation (paper Sec. 6.3, Table 5; App. D.4) on the 2-D navigation env with 4 landmarks:
# SIPO-WD with RSPO-style filtering in place of GDA (rllib_sipo.diversity.reward_switching). No dual step; an
# episode whose own D_j (its final state's WD reward, App. D.1) is below delta against some archive gets
# no task reward and trains on the intrinsic objective only; novel episodes keep their task reward.
#   rllib-sipo train file tuned_examples/navigation_4_filter.yaml
#   python benchmarks/compare.py --methods sipo-wd filter
# Where each non-default value comes from:
#   constraint_mode filter: Sec. 6.3.
#   filter_intrinsic every: every episode keeps its intrinsic reward (a strict switch would reward failing
#     the filter with a positive novelty; README, Baselines and ablations).
#   multiplier_init 10 (held, no dual step): App. D.4 keeps "all the hyperparameters ... the same as those in
#     the WD setting"; the WD setting's multipliers start at and are clipped to 10, so the intrinsic
#     weight alpha * lambda = 10 is the WD setting's strongest (and initial) one.
#   Everything else (delta 0.5, alpha 1, wd_clip 0.1, features, PPO): navigation_4_wd.yaml as committed.
navigation-4-filter:
  run: SIPO
  env: Navigation2D
  stop:
    num_env_steps_sampled_lifetime: 160000
  config:
    env_config:
      num_landmarks: 4
    seed: 0
    num_env_runners: 0
    num_envs_per_env_runner: 32
    normalize_actions: false
    gym_env_vectorize_mode: vector_entry_point
    model_config:
      fcnet_hiddens: [64, 64]
    train_batch_size_per_learner: 4000
    minibatch_size: 500
    num_epochs: 10
    lr: 0.0003
    gamma: 0.997
    lambda_: 0.95
    clip_param: 0.2
    entropy_coeff: 0.01
    diversity_measure: wd
    constraint_mode: filter
    filter_intrinsic: every
    wd_reward_form: paper
    wd_clip: 0.1
    wd_critic_lr: 0.001
    wd_critic_hidden: [64, 64]
    intrinsic_reward_at: episode_end
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    delta: 0.5
    alpha: 1.0
    multiplier_init: 10.0
    multiplier_max: 10.0
    multiplier_lr: 2.0
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
