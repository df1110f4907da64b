"""The contracts the explorers (workers/), the learner (learner/) and the evaluation
(evaluation/) stand on, so that none of them imports another: interfaces and shared
definitions, no behaviour of a room.

- policy: Observation and Policy, the next-best-view interface the evaluation flies and the
  learned planner (workers/planner.py) implements.
- planners: LearnedPlanners, how the evaluation is handed the learned planners it flies.
- ground_truth: GroundTruthLog, the ground truth an explorer logs (never trains on), handed to
  workers.service.ExplorerService by the launch layer.
- step_record: StepRecord and the MACARONS memory schema, what an explorer writes and the
  learner replays (the replay recipe).
- tracks: the training tracks (top-level `track` key).

Here: scenes (types), memory_store (its generic record and schema types), macarons_config, numpy.
Never workers, learner or evaluation.
"""
