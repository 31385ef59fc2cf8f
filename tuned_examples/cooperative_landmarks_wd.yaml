# Multi-agent SIPO-WD on CooperativeLandmarks (2 agents, 3 landmarks; paper Sec. 5.2 "Implementation").
#   rllib-sipo train file tuned_examples/cooperative_landmarks_wd.yaml
# One policy shared by both agents (shared_policy: every agent maps to that module; the observation
# carries a one-hot agent id, so the policy is agent-ID-conditioned as in the paper), and diversity
# features = the global state of all agents from info["global_state"] (Sec. 5.2: "the input of r_int is
# the global state"). Every assignment of agents to distinct landmarks is optimal, so the population
# should find different assignments.
# Where each non-default value comes from:
#   gamma 0.99, GAE 0.95, entropy 0.01, clip 0.2: Table 11 (MAPPO settings); lr 5e-4: Table 11 actor lr.
#   intrinsic_reward_at episode_end, state_stack 1, no feature normalization: the final global state (both
#     agents' positions) is the assignment, as the final position is the landmark in navigation_4_wd.yaml
#     (App. D.1). An every-step reward summed over an episode rewards longer episodes (a living bonus that
#     outbids the sparse team reward) and made D_j depend on episode length; measured on the compare's
#     seeds 0-1 (README, "Baselines and ablations compared").
#   wd_clip 0.1, wd_critic_lr 1e-3, wd_critic_hidden [64, 64], multiplier_init / multiplier_max 10, multiplier_lr 2.0:
#     as in navigation_4_wd.yaml (the same arena and landmark geometry).
#   delta auto, alpha auto: chosen by the driver after policy 1 (App. B.6; README, "Your own environment"):
#     measured delta 2.23 / 2.12 (the displaced-copy floor; the same assignment scores D ~0.1), alpha
#     0.081 / 0.048 on layouts 0 / 1. The earlier Table 9 values (delta 0.004 under wd_clip 0.01 on every
#     step) were below the same-assignment D: vacuous, plain PPO.
#   stop 100000 env steps per policy, batch 4000: ours (a small task).
cooperative-landmarks-wd:
  run: SIPO
  env: CooperativeLandmarks
  stop:
    num_env_steps_sampled_lifetime: 100000
  config:
    env_config:
      num_landmarks: 3
    seed: 0
    num_env_runners: 0
    num_envs_per_env_runner: 4
    train_batch_size_per_learner: 4000
    minibatch_size: 500
    num_epochs: 10
    lr: 0.0005
    gamma: 0.99
    lambda_: 0.95
    entropy_coeff: 0.01
    shared_policy: shared
    diversity_measure: wd
    wd_reward_form: paper
    wd_critic_lr: 0.001
    wd_clip: 0.1
    wd_critic_hidden: [64, 64]
    intrinsic_reward_at: episode_end
    diversity_features: "info:global_state"
    state_stack: 1
    feature_normalization: none
    delta: auto
    alpha: auto
    multiplier_init: 10.0
    multiplier_max: 10.0
    multiplier_lr: 2.0
  sipo:
    num_policies: 3
    archive_episodes: 20
    archive_explore: true
