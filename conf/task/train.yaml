# @package _global_
# task=train (default): explorers fly, write the memory; one learner replays it.
task_name: train
train:
  # Ground-truth coverage curve of every finished training trajectory (logged, never trained on).
  log_coverage: true
  # Live display (rich) of explorers and learner; off when stdout is not a terminal.
  progress: true
  # Seconds between two looks of the supervisor at its actors.
  poll_s: 0.5
# Fault injection for tests: {explorer: i, after_steps: s} makes explorer i's process exit once.
fault: null
