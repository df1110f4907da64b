"""The contracts the explorers (workers/), the learner (learner/) and the evaluation
(evaluation/) stand on, so that none of them imports another: interfaces and shared
definitions, no behaviour of a room.

- tracks: the training tracks (top-level `track` key).

Here: conf_errors. Never workers, learner or evaluation.
"""
