description: "Pilot, part 2: random, kcenter and dadagger on more seeds."
base:
  env: HalfCheetah-v5
  expert: half-cheetah-sac
  iterations: 12
  initial_steps: 200
  rollout_episodes: 1
  eval_episodes: 5
  num_envs: 5
  hidden: [256, 128]
  activation: tanh
  dropout: 0.1
  head: regression
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  fit: finetune
  finetune_epochs: 5
  patience: 3
  act: mean
  alpha: 0.1
  members: 10
grid:
  - {method: [random, kcenter, dadagger]}
seeds: [1, 2, 3]
report:
  expert_return: 6204.2
