description: 'Dataset construction with car-racing-tuned''s learner and speed: CarRacing
  at 45 units/s from an EMPTY dataset, DADAgger M=10 alpha=0.1, 50 iterations x 3
  seeds, one-shot refit, 20 test tracks.'
command: dadagger sweep dataset-construction-tuned --out runs/dataset-construction-tuned
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  env_kwargs:
    action_repeat: 3
    obs_size: 48
    target_speed: 45
  initial_episodes: 0
  iterations: 50
  rollout_episodes: 1
  eval_episodes: 3
  test_episodes: 20
  num_envs: 5
  head: classification
  bins: 20
  hidden:
  - 64
  dropout: 0.5
  cnn_channels:
  - 24
  - 36
  - 48
  - 64
  class_weighting: false
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 25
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
  oneshot: true
  # pinned when the learner's defaults changed (issue #26): the recipe these runs used
  activation: "tanh"
  lr_schedule: "constant"
grid:
- {}
seeds:
- 0
- 1
- 2
report:
  expert_return: 878.4
runs:
  dadagger-s0:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
      target_speed: 45
    expert: car-racing-pid
    method: dadagger
    uncertainty: dropout
    members: 10
    alpha: 0.1
    threshold: null
    disagreement: auto
    iterations: 50
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: null
    rollout_episodes: 1
    rollout_reset_options: {}
    eval_episodes: 3
    eval_every: 5
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 5
    max_episode_steps: null
    act: sample
    head: classification
    bins: 20
    hidden:
    - 64
    activation: tanh
    dropout: 0.5
    cnn_channels:
    - 24
    - 36
    - 48
    - 64
    normalize_obs: true
    fit: finetune
    epochs: 25
    finetune_epochs: 3
    patience: 3
    precision: bf16
    batch_size: 64
    lr: 0.001
    optimizer: adam
    weight_decay: 0.0
    class_weighting: false
    val_fraction: 0.1
    diagnose_missed: false
    wrong_tolerance: 0.1
    oneshot: true
    log: []
    record_rollouts: false
    expert_timeout: 600.0
    trust_pickle: false
    seed: 0
    threads: 1
    device: auto
  dadagger-s1:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
      target_speed: 45
    expert: car-racing-pid
    method: dadagger
    uncertainty: dropout
    members: 10
    alpha: 0.1
    threshold: null
    disagreement: auto
    iterations: 50
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: null
    rollout_episodes: 1
    rollout_reset_options: {}
    eval_episodes: 3
    eval_every: 5
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 5
    max_episode_steps: null
    act: sample
    head: classification
    bins: 20
    hidden:
    - 64
    activation: tanh
    dropout: 0.5
    cnn_channels:
    - 24
    - 36
    - 48
    - 64
    normalize_obs: true
    fit: finetune
    epochs: 25
    finetune_epochs: 3
    patience: 3
    precision: bf16
    batch_size: 64
    lr: 0.001
    optimizer: adam
    weight_decay: 0.0
    class_weighting: false
    val_fraction: 0.1
    diagnose_missed: false
    wrong_tolerance: 0.1
    oneshot: true
    log: []
    record_rollouts: false
    expert_timeout: 600.0
    trust_pickle: false
    seed: 1
    threads: 1
    device: auto
  dadagger-s2:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
      target_speed: 45
    expert: car-racing-pid
    method: dadagger
    uncertainty: dropout
    members: 10
    alpha: 0.1
    threshold: null
    disagreement: auto
    iterations: 50
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: null
    rollout_episodes: 1
    rollout_reset_options: {}
    eval_episodes: 3
    eval_every: 5
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 5
    max_episode_steps: null
    act: sample
    head: classification
    bins: 20
    hidden:
    - 64
    activation: tanh
    dropout: 0.5
    cnn_channels:
    - 24
    - 36
    - 48
    - 64
    normalize_obs: true
    fit: finetune
    epochs: 25
    finetune_epochs: 3
    patience: 3
    precision: bf16
    batch_size: 64
    lr: 0.001
    optimizer: adam
    weight_decay: 0.0
    class_weighting: false
    val_fraction: 0.1
    diagnose_missed: false
    wrong_tolerance: 0.1
    oneshot: true
    log: []
    record_rollouts: false
    expert_timeout: 600.0
    trust_pickle: false
    seed: 2
    threads: 1
    device: auto
