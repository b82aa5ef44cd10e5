description: 'Learner recipe pilot (#26): behaviour cloning on the first N expert steps
  (iterations 0) on HalfCheetah-v5 and Hopper-v5, the current default against one change
  at a time; pilot seeds 100-101 (the confirmation uses fresh seeds).'
base:
  iterations: 0
  method: dagger
  eval_episodes: 10
  num_envs: 5
  hidden: [256, 128]
  activation: tanh
  dropout: 0.1
  head: regression
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  patience: 3
grid:
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  activation: [relu]
  hidden: [[256, 256], [256, 256, 256]]
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  output: [tanh]
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  dropout: [0.0]
- env: [HalfCheetah-v5]
  expert: [half-cheetah-sac]
  initial_steps: [1000, 5000, 20000]
  fit_steps: [20000]
  lr_schedule: [cosine]
  patience: [null]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  activation: [relu]
  hidden: [[256, 256], [256, 256, 256]]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  output: [tanh]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  dropout: [0.0]
- env: [Hopper-v5]
  expert: [hopper-sac]
  initial_steps: [1000, 5000, 20000]
  fit_steps: [20000]
  lr_schedule: [cosine]
  patience: [null]
seeds: [100, 101]
report:
  expert_return:
    HalfCheetah-v5: 6204.2
    Hopper-v5: 3260.5
