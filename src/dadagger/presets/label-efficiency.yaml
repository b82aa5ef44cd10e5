description: "Label efficiency: every query rule against DAgger and random querying from a start set of a few hundred labels, on HalfCheetah-v5, Hopper-v5 and dadagger/CarRacing-v0; alpha 0.05/0.1/0.2 (Car Racing 0.3), 5 seeds."
# What it measures (`dadagger report DIR`): per rule, the expert labels needed to reach 80/90/95%
# of the expert's return and the area under return-versus-labels, with seed-level errors.
# The start sets are below one expert episode (`initial_steps`), so that the rule, not the start
# set, decides what the learner learns. Each env block is one grid block per rule family; keys a
# rule ignores are normalised away (DAgger's alpha, M of rules that never score).
base:
  iterations: 20
  eval_episodes: 5
  rollout_episodes: 1
  num_envs: 5
  members: 10
  uncertainty: dropout
  act: mean
  optimizer: adam
  lr: 0.001
  batch_size: 64
  epochs: 30
  activation: tanh  # pinned with lr_schedule: the recipe its results were made with (issue #26)
  lr_schedule: constant
  fit: finetune
  finetune_epochs: 3
  patience: 3
grid:
  # HalfCheetah-v5, the SAC expert of results/half-cheetah-expert (6,204 over 10 episodes)
  - &cheetah
    env: HalfCheetah-v5
    expert: half-cheetah-sac
    initial_steps: 300
    hidden: [[256, 128]]
    activation: tanh
    dropout: 0.1
    head: regression
    # 12 epochs a warm-started fit, not the base's 3: with a few hundred labels 3 epochs are a
    # few dozen gradient steps, and the return then follows the number of fits more than the
    # labels (results/label-efficiency/explore/README.md)
    finetune_epochs: 12
    method: [random, dadagger, sliced, kcenter, calibrated, novelty, novel-disagreement]
    alpha: [0.05, 0.1, 0.2]
  - {<<: *cheetah, method: [dagger], alpha: [1.0]}
  # Hopper-v5 (episodes end when it falls), the SAC expert of results/hopper-expert (3,261 over 10 episodes)
  - &hopper
    env: Hopper-v5
    expert: hopper-sac
    initial_steps: 300
    hidden: [[256, 128]]
    activation: tanh
    dropout: 0.1
    head: regression
    finetune_epochs: 12  # as HalfCheetah's, above
    method: [random, dadagger, sliced, kcenter, calibrated, novelty, novel-disagreement]
    alpha: [0.05, 0.1, 0.2]
  - {<<: *hopper, method: [dagger], alpha: [1.0]}
  # dadagger/CarRacing-v0 at car-racing-empty-start's settings (30 units/s, 2 roll-outs an
  # iteration, the learner acting with dropout off), where the rules were seen to build a
  # driving dataset. One alpha, 0.3: while the learner is bad its roll-outs last ~35 states, so
  # alpha <= 0.2 of one roll-out bought 3-10 labels an iteration and no rule drove (the first
  # design of this block, at car-racing-tuned's 45 units/s: results/label-efficiency/README.md).
  - &car
    env: dadagger/CarRacing-v0
    expert: car-racing-pid
    env_kwargs: {action_repeat: 3, obs_size: 48}
    initial_steps: 300
    iterations: 20
    rollout_episodes: 2
    eval_episodes: 3
    eval_every: 2
    num_envs: 3
    head: classification
    bins: 20
    hidden: [[64]]
    dropout: 0.5
    cnn_channels: [[24, 36, 48, 64]]
    class_weighting: false
    epochs: 25
    precision: bf16
    method: [random, dadagger, sliced, kcenter, calibrated, novelty, novel-disagreement]
    alpha: [0.3]
  - {<<: *car, method: [dagger], alpha: [1.0]}
seeds: [0, 1, 2, 3, 4]
report:
  # each expert's mean return over its seeded evaluation episodes (results/*-expert/)
  expert_return:
    HalfCheetah-v5: 6204.2
    Hopper-v5: 3260.5
    dadagger/CarRacing-v0: 823.4
