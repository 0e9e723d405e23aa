# MAPPO: ERPPO's machinery with the entropy term off and the official recipe's options
# (Yu et al. 2022, marlbenchmark/on-policy): centralized critic on the global state, value normalization,
# Huber value loss (delta 10), LayerNorm MLPs, one minibatch x 15 epochs, max_grad_norm 10.
# Not used from the recipe: separate gradient clipping per network (one clip over all parameters here).
MaritimeSearch-v0: &maritime
  n_envs: 8
  n_timesteps: !!float 2e6
  policy: CentralizedCriticPolicy
  n_steps: 200
  batch_size: 8000
  n_epochs: 15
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
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), layer_norm=True, normalize_value=True)"

MaritimeSearchDiscrete-v0:
  <<: *maritime
