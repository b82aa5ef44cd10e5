description: "Paper Table 1: CarRacing, DADAgger M in {10,25} x alpha in {0.1,0.2,0.4}, random at those alphas, DAgger; 10 iterations x 5 seeds (50 runs)."
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  iterations: 10
  # The authors' initial expert set had 1,139 samples. One expert lap of dadagger/CarRacing-v0
  # at their 30 units/s and 50 FPS is 1,600-2,000 steps (945-1,170 units of track), so one
  # episode is the whole number of episodes nearest to ~1,100 samples (0 is the empty start of
  # the dataset-construction preset); it gives ~1.5x the authors' start set.
  initial_episodes: 1
  # one learner lap per iteration, as the authors' loops roll out once per iteration
  rollout_episodes: 1
  # "lap success" (Table 1) = the final policy completes ALL evaluation laps; 3 fixed tracks
  # are stricter than the paper's one lap but make the per-iteration curves less noisy
  eval_episodes: 3
  num_envs: 3
  # the authors' learner: CNN (4x4 stride-2 convolutions 24/36/48/64), dropout in the fully
  # connected part, FC 64, steering as 20 classes, loss weighted by 1/(class count + 1),
  # Adam lr 1e-3, batch 256, 25 epochs, retrained each iteration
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
  # the paper acts from one dropout sample "for a fair comparison"
  act: sample
  # disagreement of the M dropout votes: entropy of the class vote (the authors took the std
  # of the argmax class indices; both are 0 when all votes agree)
  uncertainty: dropout
  disagreement: auto
grid:
  - {method: [dadagger], members: [10, 25], alpha: [0.1, 0.2, 0.4]}
  - {method: [random], alpha: [0.1, 0.2, 0.4]}
  - {method: [dagger]}
seeds: [0, 1, 2, 3, 4]
report:
  # fill in from `dadagger expert eval --env dadagger/CarRacing-v0 --expert car-racing-pid`
  expert_return: null
