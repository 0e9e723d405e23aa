# IPPO: SB3's PPO with parameter sharing on the local observation only (actor and critic read "obs").
MaritimeSearch-v0: &maritime
  n_envs: 256
  n_timesteps: !!float 2e6
  policy: sb3_erppo.erppo.CentralizedCriticPolicy
  n_steps: 32
  batch_size: 512
  n_epochs: 1
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 5e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), actor_keys=('obs',), critic_keys=('obs',), optimizer_kwargs=dict(fused=True))"

MaritimeSearchDiscrete-v0: &maritime_discrete
  <<: *maritime

# v1 (the belief map in the observation, the POS reward): the same settings.
MaritimeSearch-v1: *maritime
MaritimeSearchDiscrete-v1: *maritime_discrete
