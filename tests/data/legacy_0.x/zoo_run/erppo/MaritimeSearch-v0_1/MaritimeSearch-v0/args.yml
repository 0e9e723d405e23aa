!!python/object/apply:collections.OrderedDict
- - - algo
    - erppo
  - - conf_file
    - null
  - - device
    - auto
  - - env
    - MaritimeSearch-v0
  - - env_kwargs
    - max_steps: 20
  - - eval_env_kwargs
    - null
  - - eval_episodes
    - 5
  - - eval_freq
    - -1
  - - gym_packages
    - []
  - - hyperparams
    - batch_size: 40
      dsa:
        buffer_size: 2000
        fit_epochs: 1
        hidden_sizes: !!python/tuple
        - 8
        min_records: 20
        retrain_freq: 80
        survey_samples: 400
      n_envs: 1
      n_steps: 16
      policy_kwargs:
        net_arch:
          pi:
          - 8
          vf:
          - 8
  - - log_folder
    - /tmp/legacy_run
  - - log_interval
    - -1
  - - max_total_trials
    - null
  - - n_eval_envs
    - 1
  - - n_evaluations
    - null
  - - n_jobs
    - 1
  - - n_startup_trials
    - 10
  - - n_timesteps
    - 160
  - - n_trials
    - 500
  - - no_optim_plots
    - false
  - - num_threads
    - -1
  - - optimization_log_path
    - null
  - - optimize_hyperparameters
    - false
  - - progress
    - false
  - - pruner
    - median
  - - sampler
    - tpe
  - - save_freq
    - 80
  - - save_replay_buffer
    - false
  - - seed
    - 0
  - - storage
    - null
  - - study_name
    - null
  - - tensorboard_log
    - ''
  - - track
    - false
  - - trained_agent
    - ''
  - - trial_id
    - null
  - - truncate_last_trajectory
    - true
  - - uuid
    - false
  - - vec_env
    - dummy
  - - verbose
    - 0
  - - wandb_entity
    - null
  - - wandb_group
    - null
  - - wandb_project_name
    - sb3
  - - wandb_tags
    - []
