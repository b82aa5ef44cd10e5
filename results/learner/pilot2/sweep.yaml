description: 'Learner recipe pilot, round 2 (#26): combinations of what round 1 (../pilot)
  showed helping (a deeper ReLU net; a fixed number of gradient steps with a cosine
  schedule; dropout off), behaviour cloning on HalfCheetah-v5 and Hopper-v5, pilot seeds
  100-101 (the confirmation uses fresh seeds).'
base:
  iterations: 0
  method: dagger
  eval_episodes: 10
  num_envs: 5
  hidden: [256, 256, 256]
  activation: relu
  dropout: 0.1
  head: regression
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  patience: null
  fit_steps: 20000
  lr_schedule: cosine
grid:
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  fit_steps: [20000, 50000]
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  dropout: [0.0]
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  fit_steps: [null]
  lr_schedule: [constant]
  patience: [3]
  weight_decay: [0.0001]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  fit_steps: [20000, 50000]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  dropout: [0.0]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  fit_steps: [null]
  lr_schedule: [constant]
  patience: [3]
  weight_decay: [0.0001]
seeds: [100, 101]
report:
  expert_return:
    HalfCheetah-v5: 6204.2
    Hopper-v5: 3260.5
