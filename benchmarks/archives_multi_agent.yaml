# Archives for benchmarks/intrinsic_reward.py --part accuracy (issue 14): real global states of trained
# policies on CooperativeLandmarks (2 agents, 3 landmarks), every-step log-form SIPO-RBF on
# info["global_state"] with 4 stacked states (d = 16, min-max normalized as in training), one shared
# policy, 3 policies, 1000 archived episodes each (both agents' rows carry the same global state).
#   OMP_NUM_THREADS=1 rllib-sipo train file benchmarks/archives_multi_agent.yaml --storage-path /tmp/sipo-bench --num-cpus 1
archives-multi-agent:
  run: SIPO
  env: CooperativeLandmarks
  stop:
    num_env_steps_sampled_lifetime: 40000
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
    entropy_coeff: 0.01
    shared_policy: shared
    diversity_measure: rbf
    rbf_reward_form: log
    diversity_features: "info:global_state"
    state_stack: 4
    delta: 5.0
    alpha: 0.01
  sipo:
    num_policies: 3
    archive_episodes: 1000
    archive_explore: true
    archive_keep_observations: false
