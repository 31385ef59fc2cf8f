# SIPO-WD on the 2-D navigation env with 5 landmarks (paper Sec. 4.1 and 5.2, Eq. 8).
#   rllib-sipo train file tuned_examples/navigation_5_wd.yaml
# Reward form: Eq. 8 as written ("paper"): f(s_T) - mean f(archive final states), for the episode's
# final agent position (App. D.1), with a weight-clipped critic (WGAN) trained by RMSprop.
# Where each non-default value comes from:
#   PPO settings, envs, model width, multiplier_max, features, state_stack, normalization, multiplier_init,
#     entropy: as in navigation_5_rbf.yaml (Table 10 and ours).
#   wd_clip 0.1: ours. The paper's 0.01 (for 72-dim GRF features) bounds a 2 -> 64 -> 64 -> 1 critic's
#     Lipschitz constant so tightly that D_j ~ 1e-3 on this 2-D task (measured); 0.1 gives D_j ~ 1 for
#     landmarks 0.6+ apart. The scale of D_j only sets the scale of delta.
#   wd_critic_lr 1e-3: ours (Table 12 uses 1e-4 with far longer runs).
#   delta 0.5, alpha 1.0, multiplier_lr 2.0: ours, for D_j ~ 1 (App. B.6: alpha * multiplier_max * delta of the
#     order of the env return). multiplier_lr 0.5 was measured against 2.0 (issue 15; README, "delta and
#     alpha on auto"): one landmark more at N_L = 4, one fewer at N_L = 5 over seeds 0-5, the same on
#     held-out seeds 6-11, so 2.0 stays.
#   normalize_actions false: speed only (issue 14): the env clips its velocities to [-1, 1] itself, as
#     RLlib's unsquash + clip did (the same actions up to float32 rounding, 6e-8); sampling ~30% faster
#     (benchmarks/throughput.py --part episodes). The README's landmark table predates it.
#   gym_env_vectorize_mode vector_entry_point: speed only (issue 14): Navigation2DVector steps the 32 env
#     copies as arrays; the same episodes as RLlib's sync vectorization, bit for bit
#     (tests/envs/test_navigation_vector.py); sampling ~1.4x faster.
#   restart_infeasible 3 (sipo block): ours (issue 15; README, "Restarting a policy whose constraint is
#     infeasible"): a policy whose lambda_j sits at multiplier_max below delta for 5 iterations in a row
#     (restart_patience) trains again with another seed and what is left of its budget, at most 3 times.
#     Measured with 6 seeds in each of three layout groups (0-5, held-out 6-11, fresh 12-17) against the
#     paper's Algorithm 1 (restart_infeasible 0): N_L = 4 3.50 / 3.50 / 3.83 against 3.50 / 3.33 / 3.83,
#     N_L = 5 4.33 / 4.67 / 4.67 against 4.50 / 4.33 / 4.33 landmarks; the same 160k env steps per policy.
navigation-5-wd:
  run: SIPO
  env: Navigation2D
  stop:
    num_env_steps_sampled_lifetime: 160000
  config:
    env_config:
      num_landmarks: 5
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
    multiplier_init: 10.0
    multiplier_max: 10.0
    multiplier_lr: 2.0
  sipo:
    num_policies: 5
    archive_episodes: 20
    archive_explore: true
    restart_infeasible: 3
