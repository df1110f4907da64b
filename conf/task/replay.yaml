# @package _global_
# task=replay: the learner alone on an existing memory (memory=<path to memory.zarr>),
# with the replay counts of the `replay:` group over the steps the memory holds.
task_name: replay
train:
  log_coverage: false
  progress: true
  poll_s: 0.5
fault: null
