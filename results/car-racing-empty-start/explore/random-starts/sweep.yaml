description: 'explore: empty start, roll-outs from random track points, budget 746'
command: dadagger sweep results/car-racing-empty-start/explore/random-starts.yaml
  --out runs/es-random
base:
  env: dadagger/CarRacing-v0
  expert: car-racing-pid
  env_kwargs:
    action_repeat: 3
    obs_size: 48
  initial_episodes: 0
  budget: 746
  iterations: 30
  rollout_episodes: 2
  rollout_reset_options:
    start: random
  eval_episodes: 3
  eval_every: 10
  test_episodes: 20
  num_envs: 3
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
  act: mean
  uncertainty: dropout
  members: 10
  oneshot: true
  # pinned when the learner's defaults changed (issue #26): the recipe these runs used
  activation: "tanh"
  lr_schedule: "constant"
grid:
- method:
  - dagger
- method:
  - kcenter
  - dadagger
  - random
  alpha:
  - 0.3
seeds:
- 0
report:
  expert_return: 823.4
runs:
  dagger-s0:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
    expert: car-racing-pid
    method: dagger
    uncertainty: dropout
    members: 1
    alpha: 1.0
    threshold: null
    disagreement: auto
    iterations: 30
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: 746
    rollout_episodes: 2
    rollout_reset_options:
      start: random
    eval_episodes: 3
    eval_every: 10
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 3
    max_episode_steps: null
    act: mean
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
  kcenter-s0:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
    expert: car-racing-pid
    method: kcenter
    uncertainty: dropout
    members: 10
    alpha: 0.3
    threshold: null
    disagreement: auto
    iterations: 30
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: 746
    rollout_episodes: 2
    rollout_reset_options:
      start: random
    eval_episodes: 3
    eval_every: 10
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 3
    max_episode_steps: null
    act: mean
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
  dadagger-s0:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
    expert: car-racing-pid
    method: dadagger
    uncertainty: dropout
    members: 10
    alpha: 0.3
    threshold: null
    disagreement: auto
    iterations: 30
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: 746
    rollout_episodes: 2
    rollout_reset_options:
      start: random
    eval_episodes: 3
    eval_every: 10
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 3
    max_episode_steps: null
    act: mean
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
  random-s0:
    env: dadagger/CarRacing-v0
    env_kwargs:
      action_repeat: 3
      obs_size: 48
    expert: car-racing-pid
    method: random
    uncertainty: dropout
    members: 1
    alpha: 0.3
    threshold: null
    disagreement: auto
    iterations: 30
    initial_episodes: 0
    initial_steps: null
    initial_data: null
    budget: 746
    rollout_episodes: 2
    rollout_reset_options:
      start: random
    eval_episodes: 3
    eval_every: 10
    eval_seed: 1000000
    test_episodes: 20
    num_envs: 3
    max_episode_steps: null
    act: mean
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
