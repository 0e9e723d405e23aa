# ERPPO on the maritime simulator (paper: gamma 0.99, GAE lambda 0.95, learning rate 5e-4, clip 0.2).
# n_envs counts oceans: the VecEnv has n_envs x n_uavs sub-envs (256 x 5 = 1280 with the paper preset), so one
# rollout of n_steps=32 is 40,960 agent-steps, cut into 80 minibatches of 512 for one epoch. An update pass costs
# about 4 us per sample and epoch on 2 cores at large minibatches plus a fixed cost per minibatch, so the epochs and
# the minibatches bound the training rate, while the gradient steps per sample set how fast it learns
# (benchmarks/train_throughput.py; the settings before 0.3, 8 oceans, n_steps 200, batch 1000, 10 epochs, are
# compared with these in benchmarks/yaml_efficiency.py). Fused Adam: one kernel per optimizer step.
MaritimeSearch-v0: &maritime
  n_envs: 256
  n_timesteps: !!float 2e6
  policy: CentralizedCriticPolicy
  n_steps: 32
  batch_size: 512
  n_epochs: 1
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 5e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  er_coef: 1.0
  # The gate: M̂ is the probability that a look from the pose fails to confirm an object in view (DSA label
  # "unconfirmed"). With the realistic sensor of easy, sar and storm, σ = 0.9 per sample puts 0.016, 0.30 and 0.65 of
  # the training samples on L1, and more in rough weather than in clear at matched altitude in every run
  # (benchmarks/gate_weather.py, results in benchmarks/results/gate_weather*.json; docs/erppo.md, "Choosing σ").
  ambiguity_threshold: 0.9
  er_gating: sample
  er_entropy: policy
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), optimizer_kwargs=dict(fused=True))"
  # DSA learner: survey + fit before training, retrained from the UAVs' detections during training.
  dsa:
    survey_samples: 20000
    detector: analytic
    fit_epochs: 30
    neighbourhood: 10.0
    retrain_freq: 1000000
    retrain_epochs: 2
    buffer_size: 200000

MaritimeSearchDiscrete-v0: &maritime_discrete
  <<: *maritime

# v1 (the belief map in the observation, the POS reward): the same settings; discrete actions kickstart from the
# greedy POS planner (sb3_erppo.kickstart: 1M agent-steps of DAgger imitation, part of the budget), then learn at a
# 5x smaller step size with a behaviour-cloning anchor on the teacher's labels that never fades (16 minibatches after
# each update, at the kickstart's step size, for the whole run: anchor_steps 1e9): without it the updates unlearn
# the imitated search (the sar learning benchmark before and after it, on the same episodes: docs/erppo.md,
# "Kickstarting").
MaritimeSearch-v1: *maritime
MaritimeSearchDiscrete-v1:
  <<: *maritime_discrete
  learning_rate: !!float 1e-4
  kickstart:
    teacher: greedy
    steps: 1000000
    rounds: 4
    epochs: 2
    learning_rate: !!float 5e-4
    anchor_steps: !!float 1e9
    anchor_batches: 16
    anchor_schedule: constant
