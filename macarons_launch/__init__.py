"""The launch wiring of MACARONS, beside the thin entry point launch.py.

One concept per module (docs/system.md, CONTRIBUTING.md):

- tasks: dispatch of the configured task (train, replay, evaluate) and its exit status;
- command_line: launch.py's shorthands and Hydra's refusals of the command line;
- config: Hydra's side (the conf folder, the plain dict, the job's run folder and overrides);
- plan: SystemPlan and plan_of, every room's config read and checked before Ray starts;
- scene_checks: every scene file and scene built once before Ray starts;
- training: the task=train / task=replay driver (claim, check, open the memory, run, summary);
- evaluate: task=evaluate, in process or over Ray actors;
- supervisor: the actors' lifecycle and restarts;
- recorder: what a run records (trajectories CSV, TensorBoard, run_state.json, summary.json);
- display: the console (live table on a terminal, else the heartbeat; the run's lines);
- lock, run_folder, processes, signals, memory, ray_local: the run folder's lock and claim,
  the Ray processes a run leaves, SIGTERM, the run's memory, the run's own local Ray.

Ray is imported only here (and in the rooms' thin actor wrappers); nothing here imports
launch.py, and no room imports this package.
"""
