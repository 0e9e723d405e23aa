# MAPPO: ERPPO's machinery with the entropy term off and the official recipe's options
# (Yu et al. 2022, marlbenchmark/on-policy): centralized critic on the global state, value normalization,
# Huber value loss (delta 10), LayerNorm MLPs, max_grad_norm 10.
# Not used from the recipe: separate gradient clipping per network (one clip over all parameters here), and its one
# minibatch x 15 epochs: the rollout, batch and epochs are ERPPO's (256 oceans, n_steps 32, batch 512, 1 epoch), so
# the two differ only where the algorithms do.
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
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 10.0
  er_coef: 0.0
  value_loss: huber
  huber_delta: 10.0
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), layer_norm=True, normalize_value=True, optimizer_kwargs=dict(fused=True))"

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
