description: "Dataset construction from an EMPTY dataset with a budget of 746 labels (the paper's final dataset): CarRacing at 30 units/s, DADAgger (M=10) at alpha 0.1 and 0.3, random querying and k-center at 0.3, and DAgger, each stopping at 746 labels; 30 iterations of 2 roll-outs x 5 seeds, a fresh learner trained once on each final dataset (one-shot) and tested on 20 unseen tracks."
# Issue #14. The paper's construction (alpha=0.1 from an empty start: dataset-construction-*)
# starves: an untrained learner leaves the road within ~16 decisions, so alpha=0.1 of one
# roll-out buys ~3 labels an iteration. Here each iteration rolls out 2 episodes, the learner
# acts with dropout off (`act: mean`), the car drives at the authors' 30 units/s, and every rule
# stops asking at 746 labels (`budget`): at alpha=0.3 that is spent by iteration ~23 of 30. The
# variants tried before this preset, one seed each, are in results/car-racing-empty-start/explore/.
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  env_kwargs: {action_repeat: 3, obs_size: 48}
  initial_episodes: 0
  budget: 746
  iterations: 30
  rollout_episodes: 2
  # the learner's misses below the selection cut, per iteration (report: missed.png); the
  # diagnostic's answers never enter the dataset
  diagnose_missed: true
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
  activation: tanh  # pinned with lr_schedule: the recipe its results were made with (issue #26)
  lr_schedule: constant
  fit: finetune
  finetune_epochs: 3
  patience: 3
  precision: bf16
  act: mean
  uncertainty: dropout
  members: 10
  oneshot: true
grid:
  - {method: [dadagger], alpha: [0.1, 0.3]}
  - {method: [random, kcenter], alpha: [0.3]}
  - {method: [dagger]}
seeds: [0, 1, 2, 3, 4]
report:
  # the expert's mean return over 20 seeded episodes at 30 units/s: results/car-racing-expert/preset-env.json
  expert_return: 823.4
