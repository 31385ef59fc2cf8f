# PBT on the 2-D navigation env with 4 landmarks (paper Eq. 1, Sec. 4.1, Table 1: "PBT" beside "IL").
#   rllib-sipo train file tuned_examples/navigation_4_pbt.yaml
#   python benchmarks/compare.py --methods pbt sipo-rbf --tasks navigation
# The 4 policies train jointly in one run (pbt_members: 4): episodes are dealt to the members in turn,
# and each member is constrained against the other 3 members' final positions of the same batch, each
# pair by D >= delta with its own multiplier (rllib_sipo.algorithm.joint_population). Table 1 compares
# PBT and IL under one measure, so every other value is navigation_4_rbf.yaml's (see its header for
# where each comes from; the paper gives no PBT-specific values).
# Budget: the stop below is per policy, as in the IL example; the driver runs the joint trial for
# 4 x 160000 env steps (each member samples a quarter) with 4 x the batch (each member ~4000 per
# iteration), so PBT and IL spend the same env steps.
navigation-4-pbt:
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
    diversity_measure: rbf
    rbf_reward_form: log
    rbf_sigma2: 0.09
    intrinsic_reward_at: episode_end
    diversity_features: [0, 1]
    state_stack: 1
    feature_normalization: none
    delta: 1.5
    alpha: 0.3
    multiplier_init: 10.0
    multiplier_max: 10.0
    multiplier_lr: 0.5
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
