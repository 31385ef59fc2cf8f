# SIPO-RBF on the grid world of Sec. 4.2 / Fig. 3 (start top-left, goal bottom-right, right/down moves).
#   rllib-sipo train file tuned_examples/gridworld_rbf.yaml
# Every path of 2(N_G - 1) moves is optimal, so iterative learning should find visibly different
# staircases / boundary paths. Diversity features: the agent's (x, y) cell (the whole observation),
# 4 recent states stacked (Sec. 5.2), min-max normalized with bounds from the archives (authors' code),
# log-form RBF novelty at every step with sigma^2 = 0.02 x 8 (Table 9 / authors' code).
# Where each non-default value comes from:
#   gamma 0.997, 10 epochs, batch 4000 (here 2000, a 16-cell world), multiplier_max 10, multiplier_lr 0.5: Table 10.
#   entropy_coeff 0.01: ours (discrete actions; keeps the early policies exploratory).
#   delta 2.0, alpha 0.05: ours (untuned starting point: log novelty per step is 0..18; App. B.6 says
#     to set delta from two unconstrained runs, D(pi_0, pi_1), times 1.2-1.4).
#   stop 40000 env steps per policy: ours (the world has 16 cells).
gridworld-rbf:
  run: SIPO
  env: GridWorld
  stop:
    num_env_steps_sampled_lifetime: 40000
  config:
    env_config:
      size: 4
    seed: 0
    num_env_runners: 0
    num_envs_per_env_runner: 8
    train_batch_size_per_learner: 2000
    minibatch_size: 250
    num_epochs: 10
    gamma: 0.997
    entropy_coeff: 0.01
    diversity_measure: rbf
    rbf_reward_form: log
    diversity_features: null
    state_stack: 4
    delta: 2.0
    alpha: 0.05
    multiplier_max: 10.0
    multiplier_lr: 0.5
  sipo:
    num_policies: 3
    archive_episodes: 10
    archive_explore: false
