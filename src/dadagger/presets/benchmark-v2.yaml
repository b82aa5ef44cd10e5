description: "Benchmark v2 (issue #21; not yet run, no results yet): every promising rule against random querying, paired by seed over 10 seeds, on HalfCheetah-v5, Hopper-v5, dadagger/CarRacing-v0 and two Meta-World tasks (pick-place-v3, peg-insert-side-v3; needs the metaworld extra); the one-shot refit at fixed label counts first, error capture on every env, an A/A comparison, Holm-corrected."
# What it measures (`dadagger report DIR`, report.test: paired): each rule against the random
# configuration that differs from it only in the rule, paired by seed (the rules of a seed share
# its start set and the iteration-0 fit), on
# - the one-shot return and success at fixed label counts (`oneshot_labels`: a fresh learner
#   fitted once on the first N labels each rule bought, draws keyed by N: datasets compared, not
#   refit histories) -- the primary measure;
# - the online AUC and final return and success;
# - error capture (`diagnose_missed`: the expert is also asked about every visited state,
#   answers never learnt from, counted apart).
# `random` with `rule_kwargs: {stream: 1}` is the A/A comparison. The rules: random, DADAgger
# (the paper's), kcenter and novelty (the label-efficiency benchmark's), and the rules that
# passed the replay screen on HalfCheetah (predicted-error, novel-error) or where episodes fail
# (failure-aware), results/screen/README.md.
# Its learner is pinned to the label-efficiency benchmark's recipe. Issue #26 changed the
# defaults to a recipe that clones better (results/learner/) but fits 20,000 steps whatever the
# data (3.5 to 81 times the fit of a 30-epoch recipe, results/learner/confirm/): at 20 iterations
# a run it would take this preset far past its compute (at most 8 h), so which recipe it runs
# with is still to decide. Its label counts are sized on a timing pilot first
# (results/benchmark-v2/timing/: HalfCheetah and Hopper so far).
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
  lr_schedule: constant  # pinned: the recipe its results were made with (issue #26)
  fit: finetune
  finetune_epochs: 12
  patience: 3
  initial_steps: 300
  diagnose_missed: true
  hidden: [256, 128]
  activation: tanh
  dropout: 0.1
  head: regression
grid:
  - &cheetah
    env: HalfCheetah-v5
    expert: half-cheetah-sac
    oneshot_labels: [[500, 1000, 2000]]
    method: [random, dadagger, kcenter, novelty, predicted-error, novel-error, failure-aware]
    alpha: [0.1]
  - {<<: *cheetah, method: [random], rule_kwargs: [{stream: 1}]}
  - {<<: *cheetah, method: [dagger], alpha: [1.0]}
  - &hopper
    env: Hopper-v5
    expert: hopper-sac
    oneshot_labels: [[400, 550, 700]]  # every rule reached 700 in the timing pilot, 4 of 9 1,000
    method: [random, dadagger, kcenter, novelty, predicted-error, novel-error, failure-aware]
    alpha: [0.1]
  - {<<: *hopper, method: [random], rule_kwargs: [{stream: 1}]}
  - {<<: *hopper, method: [dagger], alpha: [1.0]}
  # as the label-efficiency benchmark's Car Racing block (alpha 0.3: see its preset)
  - &car
    env: dadagger/CarRacing-v0
    expert: car-racing-pid
    env_kwargs: {action_repeat: 3, obs_size: 48}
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
    finetune_epochs: 3
    precision: bf16
    oneshot_labels: [[400, 800, 1200]]
    method: [random, dadagger, kcenter, novelty, predicted-error, novel-error, failure-aware]
    alpha: [0.3]
  - {<<: *car, method: [random], rule_kwargs: [{stream: 1}]}
  - {<<: *car, method: [dagger], alpha: [1.0]}
  # Meta-World's scripted policies as experts; an episode ends at its first success (500 steps
  # at most); success is the measure
  - &metaworld
    env: dadagger/MetaWorld-v0
    env_kwargs: [{task: pick-place-v3}]
    expert: metaworld:pick-place-v3
    rollout_episodes: 2
    eval_episodes: 10
    oneshot_labels: [[400, 800, 1500]]
    method: [random, dadagger, kcenter, novelty, predicted-error, novel-error, failure-aware]
    alpha: [0.1]
  - {<<: *metaworld, method: [random], rule_kwargs: [{stream: 1}]}
  - {<<: *metaworld, method: [dagger], alpha: [1.0]}
  - &peg
    <<: *metaworld
    env_kwargs: [{task: peg-insert-side-v3}]
    expert: metaworld:peg-insert-side-v3
  - {<<: *peg, method: [random], rule_kwargs: [{stream: 1}]}
  - {<<: *peg, method: [dagger], alpha: [1.0]}
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
report:
  test: paired
  expert_return:
    HalfCheetah-v5: 6204.2
    Hopper-v5: 3260.5
    dadagger/CarRacing-v0: 823.4
