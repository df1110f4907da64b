# @package _global_
# task=evaluate: fly the baselines (and later MACARONS) with ground-truth
# coverage. Sizes (points, steps, starts, voxels) come from the preset's
# `evaluation:` section; this file sets the protocol choices.
task_name: evaluate
# Which policies to run, in report order: a name or a list, e.g.
# `policy=random` or `policy=[random,oracle]` (see docs/evaluation.md).
policy: [random, volumetric, oracle]
evaluation:
  # visibility: frustum + range + depth test; backprojection: the authors' protocol.
  variant: visibility
  write_trajectories: true
  # Learned planners (policy=macarons / macarons_perfect_depth): a checkpoint path, or null for
  # freshly initialised networks (seeded with `seed`; the run says so).
  weights: null
