description: "Replay screen (#21): HalfCheetah-v5 roll-outs of DADAgger (alpha 0.1) from a 300-step start set, 6 iterations, roll-outs recorded and the expert asked about every visited state (diagnose_missed), for `dadagger screen`; development seeds 10, 11, 12, 13, on which the rules of issue #21 were designed (results/screen/README.md)."
# The label-efficiency benchmark's HalfCheetah recipe (src/dadagger/presets/label-efficiency.yaml:
# 300-step start set, [256, 128] tanh MLP, dropout 0.1, fine-tuned 12 epochs a fit with patience
# 3, M=10 dropout masks), cut to 6 iterations of 2 roll-outs (2,000 states an iteration for the
# screen), and 2 evaluation episodes an iteration (the evaluation is not what this measures).
base:
  env: HalfCheetah-v5
  expert: half-cheetah-sac
  initial_steps: 300
  iterations: 6
  rollout_episodes: 2
  eval_episodes: 2
  num_envs: 2
  hidden: [256, 128]
  activation: tanh
  dropout: 0.1
  head: regression
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  fit: finetune
  finetune_epochs: 12
  patience: 3
  act: mean
  uncertainty: dropout
  members: 10
  alpha: 0.1
  record_rollouts: true
  diagnose_missed: true
grid:
  - {method: [dadagger]}
seeds: [10, 11, 12, 13]
