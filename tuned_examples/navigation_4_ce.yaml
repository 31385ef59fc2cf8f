# The paper's CE ablation on the 2-D navigation env with 4 landmarks (Sec. 6.3, Table 5, App. D.4).
#   rllib-sipo train file tuned_examples/navigation_4_ce.yaml
# Measure: the cross-entropy of the new policy's actions under each archived policy, r_int_j =
# -log pi_j(a_t | s_t) at every step (diversity_measure ce, action_novelty_form nll), with SIPO's multi-head
# critic and Lagrangian dual step. The driver hands each policy the final checkpoints of the policies
# before it (archive_policy_checkpoints, from population.json).
# Where each non-default value comes from:
#   Everything not named below: as in navigation_4_wd.yaml (App. D.4: "the same as in the WD setting").
#   delta 3.8: App. D.4 (the CE threshold), against D_j = the per-step mean cross-entropy
#     (diversity_aggregate mean: the authors' per-step quantity).
#   alpha 0.001: App. D.4, 1/1000 of the WD setting's alpha (1.0 in navigation_4_wd.yaml).
#   intrinsic_reward_at every_step: an action is scored where it is taken (App. D.1's final-state-only
#     scoring is for state measures).
#   diversity_features, state_stack, feature_normalization: only what the archives store; CE does not read them.
navigation-4-ce:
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
    diversity_measure: ce
    action_novelty_form: nll
    intrinsic_reward_at: every_step
    diversity_aggregate: mean
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    delta: 3.8
    alpha: 0.001
    multiplier_init: 10.0
    multiplier_max: 10.0
    multiplier_lr: 2.0
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
