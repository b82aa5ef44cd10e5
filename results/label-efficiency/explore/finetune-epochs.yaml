description: Is the alpha=0.2 runs' low return at equal labels a rule effect or too
  few gradient steps? HalfCheetah-v5 block of label-efficiency, random and kcenter
  at alpha 0.2, fine-tuning for 3 (the preset's) or 12 epochs a fit; 5 seeds.
command: dadagger sweep results/label-efficiency/explore/finetune-epochs.yaml --out
  runs/le-finetune
base:
  iterations: 20
  eval_episodes: 5
  rollout_episodes: 1
  num_envs: 5
  members: 10
  uncertainty: dropout
  act: mean
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  fit: finetune
  finetune_epochs: 3
  patience: 3
grid:
- env: HalfCheetah-v5
  expert: half-cheetah-sac
  initial_steps: 300
  hidden:
  - - 256
    - 128
  activation: tanh
  dropout: 0.1
  head: regression
  method:
  - random
  - kcenter
  alpha:
  - 0.2
  finetune_epochs:
  - 3
  - 12
seeds:
- 0
- 1
- 2
- 3
- 4
report:
  expert_return:
    HalfCheetah-v5: 6204.2
