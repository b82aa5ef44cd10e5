description: "Replay screen (#21): Hopper-v5 roll-outs of DADAgger (alpha 0.1) from a 300-step start set, 6 iterations of 4 roll-outs, roll-outs recorded and the expert asked about every visited state (diagnose_missed), for `dadagger screen`; development seeds 10, 11, 12, on which the rules of issue #21 were designed (results/screen/README.md)."
# half-cheetah.yaml's recipe on Hopper-v5 (the label-efficiency benchmark's Hopper block, with
# the SAC expert of results/hopper-expert): episodes end when the hopper falls (terminated), so
# this is where a rule that reads how episodes ended (failure-aware) has something to find. 4
# roll-outs an iteration, not 2: a poor learner falls within a few hundred steps.
base:
  env: Hopper-v5
  expert: hopper-sac
  initial_steps: 300
  iterations: 6
  rollout_episodes: 4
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
seeds: [10, 11, 12]
