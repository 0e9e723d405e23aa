# SB3's DQN with parameter sharing on the local observation (discrete actions only).
MaritimeSearchDiscrete-v0: &maritime_discrete
  n_envs: 64
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  vec_env_wrapper:
    - stable_baselines3.common.vec_env.VecExtractDictObs:
        key: obs
  learning_rate: !!float 5e-4
  buffer_size: 500000
  learning_starts: 10000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  # update-to-data ratio: gradient_steps / (n_envs x n_uavs) = 32 / 320 = 0.1 gradient steps per agent-step, as
  # before 0.3 (4 oceans, 2 gradient steps); many sub-envs per call only make the collection cheap
  # (benchmarks/offpolicy_throughput.py)
  gradient_steps: 32
  target_update_interval: 2000
  exploration_fraction: 0.2
  exploration_final_eps: 0.05
  policy_kwargs: "dict(net_arch=[128, 128])"

# v1 (the belief map in the observation, the POS reward): the same settings.
MaritimeSearchDiscrete-v1: *maritime_discrete
