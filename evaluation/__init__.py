"""Ground-truth coverage benchmark: surface points, coverage, AUC, policies, reports.

Modules: config (typed settings), surface_points (ground-truth points),
coverage (visibility / back-projection coverage, tracker), metrics (AUC),
voxels (occupancy grid of the volumetric baseline), policy (the Policy
interface and Observation), baselines (random walk, volumetric, oracle),
runner (fly policies from seeded starts), reports (files), task (the
`task=evaluate` body), recompute (independent check of a trajectory file).
See docs/evaluation.md.
"""
