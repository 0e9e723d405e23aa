!!python/object/apply:collections.OrderedDict
- - - ambiguity_threshold
    - 0.5
  - - batch_size
    - 40
  - - clip_range
    - 0.2
  - - dsa
    - buffer_size: 2000
      fit_epochs: 1
      hidden_sizes: !!python/tuple
      - 8
      min_records: 20
      retrain_freq: 80
      survey_samples: 400
  - - ent_coef
    - 0.0
  - - er_coef
    - 1.0
  - - er_entropy
    - policy
  - - er_gating
    - batch
  - - gae_lambda
    - 0.95
  - - gamma
    - 0.99
  - - learning_rate
    - 0.0005
  - - max_grad_norm
    - 0.5
  - - n_envs
    - 1
  - - n_epochs
    - 10
  - - n_steps
    - 16
  - - n_timesteps
    - 2000000.0
  - - policy
    - CentralizedCriticPolicy
  - - policy_kwargs
    - net_arch:
        pi:
        - 8
        vf:
        - 8
  - - vf_coef
    - 0.5
