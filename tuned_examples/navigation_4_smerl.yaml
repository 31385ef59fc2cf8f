# The SMERL baseline (Kumar et al. 2020; paper Sec. 6.1, App. D.3) on the 2-D navigation env with 4 landmarks:
# one PPO policy conditioned on a one-hot latent z of 4 values appended to the observation, a discriminator
# q(z | s) on the final agent position, and the intrinsic reward alpha * (log q(z | s) + log 4) paid to the
# episodes whose task return reaches smerl_return_threshold. Each latent is one policy of the population.
#   rllib-sipo train file tuned_examples/navigation_4_smerl.yaml
#   python benchmarks/compare.py --methods sipo-wd smerl
# Where each non-default value comes from:
#   method smerl, alpha 0.1 (the method's default): App. D.3 ("the scaling factor of intrinsic rewards is 0.1").
#   smerl_return_threshold 0.9: App. D.3's rule, 0.9 x the task's success return (a landmark pays 1).
#   smerl_latents 4: the population's num_policies (one latent per policy).
#   features [0, 1], state_stack 1, feature_normalization none, episode_end: App. D.3 ("the input of the
#     discriminator is the same as the input we use for SIPO-WD"): navigation_4_wd.yaml's values.
#   No delta, no multiplier or WD critic settings: SMERL has none (they would be refused).
#   gym_env_vectorize_mode sync (RLlib's default): SMERL wraps each env copy to append its latent.
#   Everything else (PPO, envs, model, the 160k env steps per policy; the driver gives the one policy
#     4 x 160k): navigation_4_wd.yaml as committed. Not tuned.
navigation-4-smerl:
  run: SIPO
  env: Navigation2D
  stop:
    num_env_steps_sampled_lifetime: 160000
  config:
    method: smerl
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
    smerl_latents: 4
    smerl_return_threshold: 0.9
    intrinsic_reward_at: episode_end
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
