# The fix-L ablation (paper Sec. 6.3, Table 5; App. D.4) on the 2-D navigation env with 4 landmarks:
# SIPO-WD with the Lagrange multiplier fixed at 0.2 instead of learned by dual ascent.
#   rllib-sipo train file tuned_examples/navigation_4_fixl.yaml
#   python benchmarks/compare.py --methods sipo-wd fix-l     # against SIPO-WD under the same driver and budget
# Where each non-default value comes from:
#   hold_multipliers true, multiplier_init 0.2: App. D.4 ("fix-L: we set the Lagrange multiplier to be 0.2").
#   Everything else: navigation_4_wd.yaml as committed (the paper applies its ablations to SIPO-WD,
#     Sec. 6.3); multiplier_max, multiplier_lr are unused with a fixed multiplier.
navigation-4-fixl:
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
    multiplier_init: 0.2
    hold_multipliers: true
    multiplier_max: 10.0
    multiplier_lr: 2.0
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
