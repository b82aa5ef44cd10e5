description: "Dataset construction on HalfCheetah-v5 from an EMPTY dataset: the recommended rule, random querying and DAgger at label budgets of 2,000, 4,000, 6,000 and 8,000, 3 seeds; a fresh learner trained once on each final dataset (one-shot)."
# Issue #14, item 2: the smallest dataset whose one-shot learner reaches 80% of the expert's
# return (6,204: results/half-cheetah-expert), each rule at the same budget. Every run starts
# from nothing (iteration 0 labels no state; the untrained policy drives iteration 1) and stops
# asking when its budget is spent; the iterations are those that spend it: 2 roll-outs of
# 1,000 steps per iteration, alpha=0.2 -> 400 labels an iteration (DAgger: 2,000).
base:
  env: HalfCheetah-v5
  expert: half-cheetah-sac
  initial_episodes: 0
  rollout_episodes: 2
  eval_episodes: 5
  eval_every: 5
  num_envs: 5
  hidden: [256, 128]
  activation: tanh
  dropout: 0.1
  head: regression
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  lr_schedule: constant  # pinned: the recipe its results were made with (issue #26)
  fit: finetune
  finetune_epochs: 3
  patience: 3
  act: mean
  uncertainty: dropout
  members: 10
  alpha: 0.2
  oneshot: true
  # the learner's misses below the selection cut, per iteration (report: missed.png); the
  # diagnostic's answers never enter the dataset
  diagnose_missed: true
grid:
  - {budget: [2000], iterations: [5], method: [kcenter, random]}
  - {budget: [2000], iterations: [1], method: [dagger]}
  - {budget: [4000], iterations: [10], method: [kcenter, random]}
  - {budget: [4000], iterations: [2], method: [dagger]}
  - {budget: [6000], iterations: [15], method: [kcenter, random]}
  - {budget: [6000], iterations: [3], method: [dagger]}
  - {budget: [8000], iterations: [20], method: [kcenter, random]}
  - {budget: [8000], iterations: [4], method: [dagger]}
seeds: [0, 1, 2]
report:
  expert_return: 6204.2
