# SAC with parameter sharing on the local observation (continuous actions only).
MaritimeSearch-v0: &maritime
  n_envs: 64
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  vec_env_wrapper:
    - stable_baselines3.common.vec_env.VecExtractDictObs:
        key: obs
  learning_rate: !!float 5e-4
  buffer_size: 1000000
  learning_starts: 10000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  # update-to-data ratio: gradient_steps / (n_envs x n_uavs) = 64 / 320 = 0.2 gradient steps per agent-step, as
  # before 0.3 (4 oceans, 4 gradient steps); many sub-envs per call only make the collection cheap
  # (benchmarks/offpolicy_throughput.py)
  gradient_steps: 64
  policy_kwargs: "dict(net_arch=[128, 128])"

# v1 (the belief map in the observation, the POS reward): the same settings.
MaritimeSearch-v1: *maritime
