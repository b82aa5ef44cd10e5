description: "Paper Table 1: CarRacing, DADAgger M in {10,25} x alpha in {0.1,0.2,0.4}, random at those alphas, DAgger; 10 iterations x 5 seeds (50 runs)."
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  iterations: 10
  # Each steering decision is held for 3 physics steps (50 FPS -> 16.7 decisions/s) and the
  # learner sees the state image area-averaged to 48x48: consecutive 50 FPS frames are nearly
  # identical, and at 96x96 the CNN fits ~8x slower (362 against ~3,000 images/s per core),
  # which would make this preset days of compute on 2 cores. One expert lap is then ~570
  # decisions, so 2 expert episodes give ~1,140 samples: the authors' start set had 1,139.
  env_kwargs: {action_repeat: 3, obs_size: 48}
  initial_episodes: 2
  # one learner lap per iteration, as the authors' loops roll out once per iteration
  rollout_episodes: 1
  # "lap success" (Table 1) = the final policy completes ALL evaluation laps; 3 fixed tracks
  # are stricter than the paper's one lap but make the per-iteration curves less noisy
  eval_episodes: 3
  # the final policy on 20 further tracks (seeds 999,980-999,999), never seen in the run
  test_episodes: 20
  num_envs: 3
  # the authors' learner: CNN (4x4 stride-2 convolutions 24/36/48/64), dropout in the fully
  # connected part, FC 64, steering as 20 classes, loss weighted by 1/(class count + 1),
  # Adam lr 1e-3, batch 256, 25 epochs, retrained each iteration (here: fine-tuned, see below)
  head: classification
  bins: 20
  hidden: [64]
  dropout: 0.5
  # four 4x4 stride-2 convolutions: 48 -> 23 -> 10 -> 4 -> 1
  cnn_channels: [24, 36, 48, 64]
  class_weighting: true
  optimizer: adam
  lr: 0.001
  batch_size: 256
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
  # the expert's mean return over 20 (Car Racing) or 10 (Half Cheetah) seeded episodes: results/car-racing-expert/preset-env.json
  expert_return: 823.4
