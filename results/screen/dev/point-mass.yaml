description: "Replay screen (#21): dadagger/PointMass-v0 roll-outs of DADAgger (alpha 0.2) from one expert episode, 6 iterations of 4 roll-outs, roll-outs recorded and the expert asked about every visited state (diagnose_missed), for `dadagger screen`; development seeds 10, 11, 12, on which the rules of issue #21 were designed (results/screen/README.md)."
base:
  env: dadagger/PointMass-v0
  expert: point-mass
  initial_episodes: 1
  iterations: 6
  rollout_episodes: 4
  eval_episodes: 2
  num_envs: 2
  hidden: [32, 32]
  epochs: 30
  members: 10
  alpha: 0.2
  record_rollouts: true
  diagnose_missed: true
grid:
  - {method: [dadagger]}
seeds: [10, 11, 12]
