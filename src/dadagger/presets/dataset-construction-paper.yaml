description: "Paper dataset construction: CarRacing from an EMPTY dataset, DADAgger M=10 alpha=0.1, 50 iterations x 3 seeds."
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  # as in car-racing-paper.yaml: steering held 3 physics steps, 48x48 observations
  env_kwargs: {action_repeat: 3, obs_size: 48}
  # empty start: iteration 0 labels nothing; the untrained policy drives iteration 1
  initial_episodes: 0
  iterations: 50
  rollout_episodes: 1
  eval_episodes: 3
  # the final policy and the one-shot learner, each on 20 further unseen tracks
  test_episodes: 20
  num_envs: 3
  # learner as in car-racing-paper.yaml
  head: classification
  bins: 20
  hidden: [64]
  dropout: 0.5
  cnn_channels: [24, 36, 48, 64]
  class_weighting: true
  optimizer: adam
  lr: 0.001
  batch_size: 256
  epochs: 25
  activation: tanh  # pinned with lr_schedule: the recipe its results were made with (issue #26)
  lr_schedule: constant
  # Compute recipe (issue #12; network, loss and optimiser as above): the first fit of a run (and the one-shot refit)
  # trains a fresh net for up to `epochs`, every later one fine-tunes the last weights for 3 epochs over
  # the whole aggregated dataset (instead of refitting from scratch: quadratic in iterations),
  # each fit stops after 3 epochs without a better validation loss (best epoch kept), the CNN
  # trains under bf16 autocast, and the policy is evaluated at every 5th iteration only.
  fit: finetune
  finetune_epochs: 3
  patience: 3
  precision: bf16
  eval_every: 5
  act: sample
  uncertainty: dropout
  method: dadagger
  members: 10
  alpha: 0.1
  # then a FRESH learner trained once on the final dataset and evaluated (oneshot.json)
  oneshot: true
grid:
  - {}
# The paper reports one run (746 samples at the end). 50 iterations retrain on a growing dataset
# 50 times, so each seed costs ~5x a Table 1 run; 3 seeds show the spread at 3/5 of the cost.
seeds: [0, 1, 2]
report:
  # the expert's mean return over 20 (Car Racing) or 10 (Half Cheetah) seeded episodes: results/car-racing-expert/preset-env.json
  expert_return: 823.4
