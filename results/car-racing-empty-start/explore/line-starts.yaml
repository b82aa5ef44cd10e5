description: "explore: empty-start construction at 30 units/s, budget 746"
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  env_kwargs: {action_repeat: 3, obs_size: 48}
  initial_episodes: 0
  budget: 746
  iterations: 30
  rollout_episodes: 2
  eval_episodes: 3
  eval_every: 10
  test_episodes: 20
  num_envs: 3
  head: classification
  bins: 20
  hidden: [64]
  dropout: 0.5
  cnn_channels: [24, 36, 48, 64]
  class_weighting: false
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 25
  fit: finetune
  finetune_epochs: 3
  patience: 3
  precision: bf16
  act: mean
  uncertainty: dropout
  members: 10
  oneshot: true
grid:
  - {method: [dagger]}
  - {method: [kcenter, dadagger, random], alpha: [0.3]}
seeds: [0]
report:
  expert_return: 823.4
