# Top-level settings. `workers` is a plain key (not a group) so that
# `python launch.py workers=4` works (REFERENCE.md, Hydra facts). task=train: explorers (null: 1);
# task=evaluate: Ray actors the trajectories are spread over (null: every core).
defaults:
  - preset: cpu
  - scene: procedural
  - margin: arctan
  - task: train
  - replay: paper
  - _self_

workers: null
seed: 0
# Training track: `rgb` (MACARONS: depth from the depth network, RGB images only) or the
# ablation `perfect_depth` (the paper's MACARONS-NBV setting: explorers perceive the renderer's
# depth, occupancy and coverage learn from it, the depth network is not trained: replay.depth
# is forced to 0). Named in config.yaml, summary.json, checkpoints, exported weights and the
# console; a run keeps its track. task=evaluate refuses perfect_depth (use the policy
# macarons_perfect_depth).
track: rgb
# null: Hydra's output folder for this job (HydraConfig runtime.output_dir).
run_dir: null
resume: null
# The learner's own keys are the preset's (`learner:` in conf/preset/); this one is the same for
# every preset. true: a resume whose checkpoints/latest.pt is missing or cannot be read starts
# the learner fresh (learner.initial_weights, or new networks) instead of being refused; for the
# session whose command says so only (a resume may set it, the next one is refused again).
learner:
  fresh_on_resume: false
  # The largest share of the learner's item reads it may refuse as damaged (a chunk missing or
  # failing its checksum) before the run ends with exit status 4, counts and items named.
  max_refused_share: 0.1
# When a training run stops by itself: trajectories per explorer and/or minutes (first reached);
# `budget=null` runs until stopped (Ctrl-C: clean stop with a final checkpoint).
budget:
  trajectories: 1
  minutes: 45
# Ray: address null starts a local Ray with num_cpus (null: all cores) on 127.0.0.1; `ray.address=<head host:port>`
# (or auto) joins a cluster (docs/system.md, Scaling out).
# explorer_threads / learner_threads: torch threads of each explorer / of the learner; null: automatic,
# cores shared out (explorer: num_cpus // (workers + 1 if the learner trains); learner: the rest).
ray:
  address: null
  num_cpus: null
  explorer_threads: null
  learner_threads: null
  # A folder: each explorer actor writes a CPU profile (cProfile, thread time) of its flight there.
  profile_dir: null
  # Ray's own log lines (its start, its warnings) go to <run_dir>/logs/ray.log; true: also to the console.
  log_to_console: false
  # GPUs each explorer / the learner asks Ray for (fractions share a GPU); null: automatic, 0 when its
  # device (explorer.device, learner.device) is the CPU, else an equal share of the visible GPUs.
  explorer_gpus: null
  learner_gpus: null
  # Custom Ray resources each explorer / the learner asks for, e.g. {explorer_node: 1} to place the
  # explorers on the nodes started with `ray start --resources='{"explorer_node": 4}'`; null: none.
  explorer_resources: null
  learner_resources: null

hydra:
  job:
    chdir: false
    # A sweep job's folder says its overrides (paths left out: they would nest folders).
    config:
      override_dirname:
        exclude_keys: [run_dir, resume, memory, memory.url, learner.initial_weights, evaluation.weights, scene.files,
                       hydra.sweep.dir]
  sweep:
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  # A sweep's table (results.md, results.csv) in its folder once every job has run.
  callbacks:
    sweep_table:
      _target_: macarons_launch.sweep_table.SweepTable
  # After the project's own help (macarons_launch/help.py): the config groups, not the
  # 200-line config dump (`python launch.py --cfg job` prints that).
  help:
    app_name: launch.py
    template: |
      config groups (group=option; Hydra):
      $APP_CONFIG_GROUPS
      Hydra's own flags: python launch.py --hydra-help
