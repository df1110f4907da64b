# Top-level settings. `workers` is a plain key (not a group) so that
# `python launch.py workers=4` works (REFERENCE.md, Hydra facts).
defaults:
  - preset: cpu
  - scene: procedural
  - margin: arctan
  - task: train
  - _self_

workers: 1
seed: 0
# null: Hydra's output folder for this job (HydraConfig runtime.output_dir).
run_dir: null
resume: null

hydra:
  job:
    chdir: false
