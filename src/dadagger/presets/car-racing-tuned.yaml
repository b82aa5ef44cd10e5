description: "Table 1 with a learner that learns: CarRacing at 45 units/s, unweighted loss, batch 64; DADAgger M in {10,25} x alpha in {0.1,0.2,0.4}, random, DAgger; 10 iterations x 5 seeds (50 runs), each final policy also tested on 20 unseen tracks."
# Until issue #12 this preset refitted a fresh CNN for 25 epochs every iteration (3.31 h for the
# sweep); it now fine-tunes (below), which changed how random querying compares: see
# results/car-racing-tuned/README.md for both recipes' numbers.
# Why this preset exists (results/car-racing-paper/README.md): with the authors' learner recipe
# (1/(count+1) class weights, batch 256) no querying rule laps, so car-racing-paper cannot tell
# the rules apart; and with a sanely trained learner at 30 units/s behaviour cloning of the start
# set alone already laps some tracks. Here the car drives at 45 units/s, where (in probes run
# before this sweep) the start set's clone lapped none of 10 tracks, and one and two DAgger
# iterations 2 and 7 of them, so the querying rules have room to differ. The expert laps 20 of 20 unseen tracks at this speed
# (results/car-racing-expert/tuned-env.json).
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  iterations: 10
  # as car-racing-paper, but faster: a lap is ~400 decisions, so 3 expert laps give ~1,100
  # samples (the authors' start set had 1,139)
  env_kwargs: {action_repeat: 3, obs_size: 48, target_speed: 45}
  initial_episodes: 3
  rollout_episodes: 1
  eval_episodes: 3
  # the final policy on 20 further tracks (seeds 999,980-999,999), never seen in the run
  test_episodes: 20
  num_envs: 5
  # the paper's CNN and 20 steering classes, trained without class weights at batch 64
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
  # Compute recipe (issue #12; network, loss and optimiser as above): the first fit of a run trains a
  # fresh net for up to `epochs`, every later one fine-tunes the last weights for 3 epochs over
  # the whole aggregated dataset (instead of refitting from scratch: quadratic in iterations),
  # each fit stops after 3 epochs without a better validation loss (best epoch kept), the CNN
  # trains under bf16 autocast, and the policy is evaluated at iterations 0, 5 and 10 only.
  fit: finetune
  finetune_epochs: 3
  patience: 3
  precision: bf16
  eval_every: 5
  act: sample
  uncertainty: dropout
  disagreement: auto
grid:
  - {method: [dadagger], members: [10, 25], alpha: [0.1, 0.2, 0.4]}
  - {method: [random], alpha: [0.1, 0.2, 0.4]}
  - {method: [dagger]}
seeds: [0, 1, 2, 3, 4]
report:
  # the expert's mean return over 20 seeded episodes at 45 units/s: results/car-racing-expert/tuned-env.json
  expert_return: 878.4
