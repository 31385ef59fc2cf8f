# The DIPG baseline (Masood & Doshi-Velez 2019; paper Sec. 6.1, App. D.3) on the 2-D navigation env with
# 4 landmarks: the MMD between the new policy's final states and those of the closest archived policy
# (smallest MMD, chosen per batch), maximized by policy gradient with the per-state witness reward
# 2 (mu_P(s) - mu_Q(s)) (rllib_sipo.diversity.mmd), weighted by alpha; no threshold, no Lagrangian.
#   rllib-sipo train file tuned_examples/navigation_4_dipg.yaml
#   python benchmarks/compare.py --methods sipo-rbf dipg
# Where each non-default value comes from:
#   diversity_measure mmd, alpha 0.1: App. D.3 (MMD coefficient swept over {0.1, 0.5, 0.9}, 0.1 kept).
#   rbf_sigma2 0.09, features [0, 1], state_stack 1, feature_normalization none, episode_end: App. D.3
#     ("the same variance factor ... and the same state as the input of the RBF kernel" as SIPO-RBF):
#     navigation_4_rbf.yaml's values. The witness reward lies in [-2, 2] (kernel means in [0, 1]).
#   No delta, no lambda settings: DIPG has neither (lambda_j reports which archive was the closest).
#   Everything else (PPO, envs, model): navigation_4_rbf.yaml as committed.
navigation-4-dipg:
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
    diversity_measure: mmd
    rbf_sigma2: 0.09
    intrinsic_reward_at: episode_end
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    alpha: 0.1
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
