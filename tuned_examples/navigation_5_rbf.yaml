# SIPO-RBF on the 2-D navigation env with 5 landmarks (paper Sec. 4.1, Table 1, App. C.1 / D.1).
#   rllib-sipo train file tuned_examples/navigation_5_rbf.yaml
#   python benchmarks/landmarks.py            # the README's landmark table (this file + its siblings)
# Reward form: the authors' log-form RBF novelty, -log(mean kernel + eps) (eps 1e-8; theirs 1e-5), of the episode's FINAL
# agent position only (App. D.1: "the intrinsic reward is only computed at the last timestep").
# Where each non-default value comes from:
#   PPO: Table 10 (navigation): gamma 0.997, GAE 0.95, 10 epochs, clip 0.2, entropy 0 (we add 0.01, see
#     below), actor lr 3e-4 (one Adam for actor and critic in RLlib), batch 4000.
#   multiplier_max 10, multiplier_lr 0.5: Table 10.
#   diversity_features [0, 1]: the agent position; the landmark part of the observation is constant.
#   state_stack 1: with final states only, stacking would make "same landmark, other approach" novel.
#   feature_normalization none: the arena is already [-1, 1]^2.
#   rbf_sigma2 0.09 (sigma 0.3): ours. Final states at one landmark lie within 2(a+b) = 0.3 of each
#     other (novelty <= 0.5); states at another landmark are > c = 0.3 and typically 0.6+ away
#     (novelty >= 2). delta 1.5 sits between (App. B.6 tunes delta the same way).
#   multiplier_init 10, alpha 0.3, entropy_coeff 0.01: ours, measured with benchmarks/landmarks.py; with
#     multiplier_init 0 the new policy first converges to the nearest (possibly archived) landmark and
#     rarely leaves it; alpha * multiplier_max * delta ~ 4.5 x the env return (App. B.6: same order).
#   num_envs_per_env_runner 32: speed only (benchmarks/overhead.py --population).
#   fcnet_hiddens [64, 64]: App. D.2 (hidden size 64); 2.7x faster updates than RLlib's [256, 256].
#   stop 160000 env steps per policy: half the authors' 320k budget.
#   normalize_actions false: speed only (issue 14): the env clips its velocities to [-1, 1] itself, as
#     RLlib's unsquash + clip did (the same actions up to float32 rounding, 6e-8); sampling ~30% faster
#     (benchmarks/throughput.py --part episodes). The README's landmark table predates it.
#   gym_env_vectorize_mode vector_entry_point: speed only (issue 14): Navigation2DVector steps the 32 env
#     copies as arrays; the same episodes as RLlib's sync vectorization, bit for bit
#     (tests/envs/test_navigation_vector.py); sampling ~1.4x faster.
navigation-5-rbf:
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
    num_policies: 5
    archive_episodes: 20
    archive_explore: true
