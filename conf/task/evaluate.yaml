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
  # Each learned policy's trajectory also writes, beside its file, the final map S_t as a coloured
  # PLY, a GLB (scene mesh, camera path, frustums, map), an oblique-view PNG and a GIF of its pose
  # frames with perceived and true depth: about 8 MB a 100-step cpu trajectory (docs/evaluation.md).
  export: true
  # Trained learned planners (policy=macarons / macarons_perfect_depth): a weights file or a
  # learner checkpoint; null: the weights that ship with the repository, `shipped_weights`
  # (relative to the repository; the run says which it used). The untrained controls
  # (macarons_untrained / macarons_perfect_depth_untrained) fly fresh networks seeded with `seed`.
  weights: null
  shipped_weights: weights/macarons-${preset_name}.pt
  # `macarons` is the RGB-only policy: a weights file recording a perfect_depth training stage is
  # refused for it (docs/evaluation.md). true: fly it anyway, with a warning (older files such as
  # the procedural-scenes file with perfect-depth occupancy and coverage, for the tables they made).
  allow_perfect_depth_stages: false
