# SIPO-WD on MuJoCo Humanoid (paper Sec. 6, Fig. 8 right: "different gaits" of 3 policies; App. C.2).
#   pip install "rllib-sipo[mujoco]"
#   rllib-sipo train file tuned_examples/humanoid_wd.yaml
# NOT TUNED HERE: Humanoid needs millions of env steps per policy, more than this project's CPU machines
# allow; the values below are the paper's where it gives them and a stated starting point otherwise.
# Diversity features: the first 45 observation dims (App. C.2) = qpos[2:] + qvel
# (rllib_sipo.envs.humanoid.HUMANOID_FEATURES), 4 states stacked (Sec. 5.2), min-max normalized over
# the archives (the default).
# Where each non-default value comes from:
#   gamma 0.99, GAE 0.95, clip 0.2, entropy 0.01, lr 5e-4: Table 11 (common SIPO hyperparameters; RLlib
#     has one Adam for actor and critic, we use the actor's lr).
#   wd_critic_lr 1e-4, multiplier_max 1, multiplier_lr 0.1: Table 12. wd_clip 0.01: Sec. 5.2. Reward form: Eq. 8.
#   fcnet_hiddens [64, 64]: App. D.2 (hidden size 64; no GRU: Humanoid's observation is the full state).
#   delta 0.004, alpha 1.0: Table 9 has no Humanoid column; GRF 3v1's SIPO-WD values (72-dim features,
#     same critic clip) as a starting point. App. B.6: set delta from D(pi_0, pi_1) of two unconstrained
#     runs (result["sipo"]["diversity_1"] of a run with alpha 0).
#   batch 16000 (minibatch 2000, 10 epochs), 2 env runners x 4 envs, 10M env steps per policy: ours (the
#     paper gives neither for Humanoid).
humanoid-wd:
  run: SIPO
  env: SIPOHumanoid
  stop:
    num_env_steps_sampled_lifetime: 10000000
  config:
    env_config:
      version: v5
    seed: 0
    num_env_runners: 2
    num_envs_per_env_runner: 4
    train_batch_size_per_learner: 16000
    minibatch_size: 2000
    num_epochs: 10
    lr: 0.0005
    gamma: 0.99
    lambda_: 0.95
    clip_param: 0.2
    entropy_coeff: 0.01
    model_config:
      fcnet_hiddens: [64, 64]
    diversity_measure: wd
    wd_reward_form: paper
    wd_critic_lr: 0.0001
    wd_clip: 0.01
    diversity_features: {slice: [0, 45]}
    state_stack: 4
    delta: 0.004
    alpha: 1.0
    multiplier_max: 1.0
    multiplier_lr: 0.1
  sipo:
    num_policies: 3
    archive_episodes: 20
