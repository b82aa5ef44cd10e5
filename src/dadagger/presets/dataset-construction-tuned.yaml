description: "Dataset construction with car-racing-tuned's learner and speed: CarRacing at 45 units/s from an EMPTY dataset, DADAgger M=10 alpha=0.1, 50 iterations x 3 seeds, one-shot refit, 20 test tracks."
# dataset-construction-paper with the changes of car-racing-tuned.yaml (see there why)
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  env_kwargs: {action_repeat: 3, obs_size: 48, target_speed: 45}
  # empty start: iteration 0 labels nothing; the untrained policy drives iteration 1
  initial_episodes: 0
  iterations: 50
  rollout_episodes: 1
  eval_episodes: 3
  # the final policy and the one-shot learner, each on 20 further unseen tracks
  test_episodes: 20
  num_envs: 5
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
seeds: [0, 1, 2]
report:
  expert_return: 878.4
