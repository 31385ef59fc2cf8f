# RSPO (Zhou et al. 2022, "Continuously Discovering Novel Strategies via Reward-Switching Policy
# Optimization"), iterative form, on the 2-D navigation env with 4 landmarks (paper Sec. 6.1, App. D.3).
#   rllib-sipo train file tuned_examples/navigation_4_rspo.yaml
# RSPO = an action-based novelty (diversity_measure ce) + reward switching instead of the Lagrangian
# (constraint_mode filter): a trajectory whose own D_j (per-step mean novelty against archive j) is below
# delta for some archive gets no task reward; there is no dual step (the multipliers stay at multiplier_init).
# Facts taken from the authors' code (github.com/footoredo/rspo-iclr-2022):
#   action_novelty_form rspo: their Gaussian "likelihood" is the log-density scaled by sigma^2 without
#     constants, i.e. the novelty ||a - mu_j(s)||^2 / 2 (rspo/distributions.py); -log pi for discrete actions.
#   filter_intrinsic rejection_rate: their default (use_dynamic_prediction_alpha) weighs the novelty reward of
#     archive j on every trajectory by 1 - the batch's acceptance rate against j (rspo/multi_agent/agent.py).
#   alpha 0.01: their novelty reward is 0.01 x the novelty (normalized_t_dis = t_dis * 0.01), exploration
#     weight 1.0 (exploration_reward_alpha); multiplier_init 1 makes the weight alpha x 1 x the rate.
# Ours: delta 1.2 (their thresholds are per task and not in the repository): App. B.6's 1.2-1.4 x D, with
#   D_1 = 0.91 measured for policy 2's first iteration against policy 1 in an 8000-step run of this file
#   (Gaussian exploration noise alone gives ~sigma^2 per dimension); a rough value, not tuned. It is
#   compared with the per-step mean novelty (diversity_aggregate mean; the authors' code uses a discounted sum,
#   gamma 0.995, of the same per-step novelty). Everything else: as in navigation_4_wd.yaml.
navigation-4-rspo:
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
    action_novelty_form: rspo
    constraint_mode: filter
    filter_intrinsic: rejection_rate
    intrinsic_reward_at: every_step
    diversity_aggregate: mean
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    delta: 1.2
    alpha: 0.01
    multiplier_init: 1.0
    multiplier_max: 1.0
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
