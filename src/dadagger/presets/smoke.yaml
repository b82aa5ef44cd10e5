description: "Seconds: PointMass, DADAgger M=5 at two alphas, random, DAgger; 2 iterations x 2 seeds (8 runs)."
base:
  env: dadagger/PointMass-v0
  expert: point-mass
  iterations: 2
  initial_episodes: 1
  rollout_episodes: 1
  eval_episodes: 3
  num_envs: 2
  hidden: [32, 32]
  epochs: 60
  activation: tanh  # pinned: the recipe before results/learner/ (issue #26)
  lr_schedule: constant  # pinned: the recipe before results/learner/ (issue #26)
grid:
  - {method: [dadagger], members: [5], alpha: [0.2, 0.5]}
  - {method: [random], alpha: [0.5]}
  - {method: [dagger]}
seeds: [0, 1]
