"""<run>/metrics/replay.csv: one row per replayed item, the items the learner really trained on;
its header once over restarts, kills before a flush and torn last rows."""

import csv
import time

import numpy as np

from learner.config import LearnerConfig
from learner.learner import UpdateResult
from learner.replay import replay_settings
from learner.service import LearnerService, LearnerSpec, MetricsLog
from memory_store.batch import BatchIds
from memory_store.config import MemoryConfig
from scenes.config import CameraConfig

HEADER = ["network", "update", "explorer", "trajectory", "step", "newest"]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_replay_csv_rows_are_the_items_of_the_batches_the_updates_used(tiny_memory, tmp_path):
    plain = tiny_memory["plain"]
    config = LearnerConfig.from_dict(plain["learner"], {"depth": 1, "occupancy": 1, "coverage": 1})
    settings = replay_settings(tiny_memory["explorer"], tiny_memory["models"], CameraConfig.from_dict(plain["camera"]),
                               config.augmentation)
    spec = LearnerSpec(config=config, settings=settings, memory=MemoryConfig.from_cfg(plain),
                       memory_url=tiny_memory["url"], run_dir=str(tmp_path), seed=0, threads=1,
                       stop_when_caught_up=True)
    service = LearnerService(spec)
    used = []                                    # the learner's own sampler calls, in order
    sample = service.learner.sampler.sample

    def recorded(name, batch_size):
        batch = sample(name, batch_size)
        used.append((name, batch.ids))
        return batch

    service.learner.sampler.sample = recorded
    service.start()
    deadline = time.monotonic() + 300
    while not service.caught_up and service.error is None and time.monotonic() < deadline:
        time.sleep(0.1)
    summary = service.stop()
    assert service.error is None and service.caught_up
    inserted = tiny_memory["result"].records[-1].step + 1
    assert summary["updates"] == {"depth": inserted, "occupancy": inserted, "coverage": inserted}

    expected, updates = [], {"depth": 0, "occupancy": 0, "coverage": 0}
    for name, ids in used:
        updates[name] += 1
        # Replaying a finished memory (stop_when_caught_up, task=replay): only the uniform draws,
        # no newest item (nothing is newly acquired).
        assert len(ids.explorer_id) == config.batch[name] and not ids.newest.any()
        expected += [[name, str(updates[name]), str(e), str(t), str(s), str(int(nw))]
                     for e, t, s, nw in zip(ids.explorer_id.tolist(), ids.trajectory.tolist(), ids.step.tolist(),
                                            ids.newest.tolist())]
    rows = _rows(tmp_path / "metrics" / "replay.csv")
    assert rows[0] == HEADER
    assert rows[1:] == expected
    assert len(expected) == sum(config.batch[n] * inserted for n in updates)


def _result(network, update, steps, newest):
    n = len(steps)
    ids = BatchIds(explorer_id=np.zeros(n, np.int64), trajectory=np.full(n, 2, np.int64), slot=np.zeros(n, np.int64),
                   generation=np.ones(n, np.int64), step=np.asarray(steps, np.int64), frame=np.full(n, -1, np.int64),
                   weights_version=np.zeros(n, np.int64), newest=np.asarray(newest, bool))
    return UpdateResult(network, update, 0.5, 0.01, ids)


def test_header_once_over_reopens_an_empty_file_and_a_torn_last_row(tmp_path):
    path = tmp_path / "metrics" / "replay.csv"
    log = MetricsLog(tmp_path)
    log.log(_result("occupancy", 1, [4, 1], [True, False]), version=0, inserts=5)
    log.close()
    log = MetricsLog(tmp_path)                          # a restarted learner appends
    log.log(_result("coverage", 1, [4, 0], [True, False]), version=0, inserts=5)
    log.close()
    assert _rows(path) == [HEADER, ["occupancy", "1", "0", "2", "4", "1"], ["occupancy", "1", "0", "2", "1", "0"],
                           ["coverage", "1", "0", "2", "4", "1"], ["coverage", "1", "0", "2", "0", "0"]]
    with open(path, "a") as f:                          # killed while its buffer was being written
        f.write("depth,7,0,2")
    log = MetricsLog(tmp_path)
    log.log(_result("depth", 1, [3], [True]), version=0, inserts=5)
    log.close()
    assert _rows(path)[-2:] == [["coverage", "1", "0", "2", "0", "0"], ["depth", "1", "0", "2", "3", "1"]]
    path.write_text("")                                 # killed before its first flush
    (tmp_path / "metrics" / "learner.csv").write_text("time,netw")   # torn header: nothing whole kept
    log = MetricsLog(tmp_path)
    log.log(_result("depth", 2, [3], [True]), version=0, inserts=5)
    log.close()
    assert _rows(path) == [HEADER, ["depth", "2", "0", "2", "3", "1"]]
    assert _rows(tmp_path / "metrics" / "learner.csv")[0] == list(MetricsLog.FIELDS)
    assert len(_rows(tmp_path / "metrics" / "learner.csv")) == 2
