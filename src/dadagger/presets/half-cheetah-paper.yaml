description: "Paper Half Cheetah: HalfCheetah-v5 with the SAC expert, DADAgger M in {10,25} x alpha in {0.1,0.2,0.4}, random, DAgger; 20 iterations x 5 seeds (50 runs)."
base:
  env: HalfCheetah-v5
  expert: half-cheetah-sac
  # The authors ran 30 iterations of 1 learner rollout each (1,000 steps). Retraining from
  # scratch each iteration on a growing dataset made cost grow with the square of the iteration
  # count. 20 is where DAgger's mean return has flattened (return.png in results/half-cheetah-paper).
  iterations: 20
  # The authors started from 50 expert rollouts (50,000 samples); a small start (2 rollouts,
  # 2,000 samples) leaves room for the querying rules to differ.
  initial_episodes: 2
  rollout_episodes: 1
  # returns are means over 5 fixed evaluation episodes (the authors reported single episodes)
  eval_episodes: 5
  num_envs: 5
  # The authors' learner: MLP 256-tanh-dropout-128-tanh-dropout-linear, MSE, from scratch each
  # iteration (here: fine-tuned, see below). Their rate is not in the paper; 0.1 keeps the mean policy close to the trained
  # one while M masks still disagree off the data (their code never trained with dropout on).
  hidden: [256, 128]
  activation: tanh
  dropout: 0.1
  head: regression
  # Adam rather than the authors' SGD lr 0.01: our start set is 25x smaller, so an epoch is
  # 25x fewer steps, and SGD at 0.01 does not fit it in 30 epochs; Adam lr 1e-3 does.
  # For their exact setting: optimizer sgd, lr 0.01 (batch 64 is theirs already).
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  lr_schedule: constant  # pinned: the recipe its results were made with (issue #26)
  # Compute recipe (issue #12; network, loss and optimiser as above): the first fit trains a fresh net
  # for up to 30 epochs, every later one fine-tunes the last weights for 3 epochs over the whole
  # aggregated dataset (the authors refit from scratch each iteration: quadratic in iterations),
  # each fit stops after 3 epochs without a better validation loss (best epoch kept), and the
  # policy is evaluated at every 2nd iteration (0, 2, ..., 20). bf16 does not help this small
  # MLP on CPU (slower in our measurement), so it trains in fp32.
  fit: finetune
  finetune_epochs: 3
  patience: 3
  eval_every: 2
  act: mean
  uncertainty: dropout
grid:
  - {method: [dagger]}
  - {method: [dadagger], members: [10, 25], alpha: [0.1, 0.2, 0.4]}
  - {method: [random], alpha: [0.1, 0.2, 0.4]}
seeds: [0, 1, 2, 3, 4]
report:
  # the expert's mean return over 20 (Car Racing) or 10 (Half Cheetah) seeded episodes: results/half-cheetah-expert/eval.json
  expert_return: 6204.2
