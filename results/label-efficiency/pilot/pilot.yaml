description: "Pilot: HalfCheetah-v5 from a 200-step start set, every rule at alpha 0.1, 3 seeds."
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
  - {method: [dagger]}
  - {method: [random, dadagger, sliced, kcenter, calibrated, novelty, novel-disagreement]}
  - {method: [dadagger, sliced], uncertainty: [bootstrap], members: [5]}
seeds: [0, 1, 2]
report:
  expert_return: 6204.2
