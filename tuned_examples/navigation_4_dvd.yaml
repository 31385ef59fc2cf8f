# The DvD baseline (Parker-Holder et al. 2020, "Effective Diversity in Population Based RL"; paper Sec. 6.1,
# App. D.3) on the 2-D navigation env with 4 landmarks: the 4 policies train jointly (pbt_members: 4, the PBT
# machinery), and each episode is paid, at its end, the change of the population's log det K when its
# behavioural embedding stands in for its member's (rllib_sipo.algorithm.reward_sources.dvd), weighted by
# alpha x the diversity weight a Thompson-sampling bandit chooses each iteration.
#   rllib-sipo train file tuned_examples/navigation_4_dvd.yaml
#   python benchmarks/compare.py --methods dvd pbt sipo-rbf --tasks navigation
# Where each non-default value comes from:
#   diversity_measure dvd, dvd_embedding actions: App. D.3 ("we concatenate the one-hot actions along a
#     trajectory as the behavioral embedding"); Navigation2D's actions are continuous velocities, so the
#     action vector stands in for the one-hot. dvd_horizon unset: the env's 1000-step time limit (App. C.1),
#     shorter episodes padded with zero actions. dvd_sigma2 unset: the embedding's length (App. D.3).
#   dvd_arms [0, 0.5]: the DvD paper's bandit arms (App. D.3: "the same Bayesian bandits"); alpha 1: the
#     chosen weight is the diversity's weight (DvD's objective J = sum of returns + w log det K).
#   intrinsic_reward_at episode_end, state_stack 1, feature_normalization none: one reward per episode, and
#     no state features are normalized (the embedding is the actions).
#   No delta, no multiplier settings: DvD has no threshold, and the bandit sets the weight.
#   Budget: as navigation_4_pbt.yaml, the stop is per policy; the driver runs the joint trial for 4 x 160000
#   env steps with 4 x the batch. Everything else (PPO, env, model): navigation_4_pbt.yaml as committed.
navigation-4-dvd:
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
    pbt_members: 4
    diversity_measure: dvd
    dvd_embedding: actions
    dvd_arms: [0.0, 0.5]
    intrinsic_reward_at: episode_end
    state_stack: 1
    feature_normalization: none
    alpha: 1.0
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
