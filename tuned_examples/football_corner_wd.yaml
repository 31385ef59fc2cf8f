# SIPO-WD on Google Research Football, academy_corner (paper Sec. 5.3, Table 4, Fig. 8).
#   rllib-sipo train file tuned_examples/football_corner_wd.yaml
# Needs the optional gfootball package: see docs/football.md for the install command.
# Env (rllib_sipo.envs.football, App. C.2): simple115v2 observations plus a one-hot agent id, "scoring,
# checkpoints" rewards summed over the agents and shared by all of them, 10 agents (MAPPO's count, Yu
# et al. 2021; the GRF engine picks, and switches, which 10 of the 11 left players they move). One
# policy shared by every agent (shared_policy, Sec. 5.2); diversity features = info["global_state"]:
# the 10 left outfield players' positions and velocities and the ball's position and velocity, 46
# numbers, 4 states stacked (Sec. 5.2) = 184, min-max normalized from the archives.
# Reward form: the temporal-difference WD reward f(s_{t+1}) - f(s_t) of the authors' code ("td";
# DESIGN.md); the paper does not say which form its Table 9 delta was set for.
# Where each non-default value comes from:
#   gamma 0.99, GAE 0.95, clip 0.2, entropy 0.01, batch 9600: Table 11 (GRF).
#   lr 5e-4: Table 11's actor lr. RLlib trains actor and critic with one Adam and one lr, so the
#     critic's 1e-3 (Table 11) cannot be set separately; Adam is invariant to vf_loss_coeff, so we keep
#     the actor's rate for both.
#   num_epochs 15, minibatch 4800 (2 mini-batches): MAPPO's GRF scripts (App. D.2: "PPO epochs and
#     mini-batch size are all the same as Yu et al. (2021)").
#   model: 64-unit layer + GRU of 64, separate actor and critic (App. D.2); ReLU (MAPPO's default);
#     max_seq_len 10 (MAPPO's data_chunk_length).
#   delta 0.01, alpha 1: Table 9 (corner, SIPO-WD). App. B.6: recalibrate delta as 1.2-1.4 x D(pi_0, pi_1).
#   multiplier_max 1, wd_critic_lr 1e-4 (discriminator lr), multiplier_lr 0.1: Table 12. wd_clip 0.01: Sec. 5.2.
#   stop 50,000,000 env steps per policy: MAPPO's GRF script for this scenario (the paper gives no
#     budget for corner; Fig. 6 uses 20M for 3v1).
#   num_policies 4: Table 4 (M = 4).
#   num_env_runners 2: speed only (the bare env runs ~130-160 env steps/s per core here,
#     docs/football.md; use one runner per free core).
football-corner-wd:
  run: SIPO
  env: Football
  stop:
    num_env_steps_sampled_lifetime: 50000000
  config:
    env_config:
      scenario: academy_corner
    seed: 0
    num_env_runners: 2
    recurrent_layer: gru        # the paper's GRU policy and critic (App. D.2); sets use_lstm
    model_config:
      fcnet_hiddens: [64]
      fcnet_activation: relu
      vf_share_layers: false
      lstm_cell_size: 64
      max_seq_len: 10
    train_batch_size_per_learner: 9600
    minibatch_size: 4800
    num_epochs: 15
    lr: 0.0005
    gamma: 0.99
    lambda_: 0.95
    clip_param: 0.2
    entropy_coeff: 0.01
    shared_policy: shared
    diversity_measure: wd
    wd_reward_form: td
    wd_critic_lr: 0.0001
    wd_clip: 0.01
    diversity_features: "info:global_state"
    state_stack: 4
    delta: 0.01
    alpha: 1.0
    multiplier_max: 1.0
    multiplier_lr: 0.1
  sipo:
    num_policies: 4
    archive_episodes: 20
    archive_explore: true
