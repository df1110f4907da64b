"""A learner process killed without warning (SIGKILL) loses no row of metrics/learner.csv or
metrics/replay.csv: every update it logged is on disk, as the checkpoint counts it."""

import csv
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

LOG_THEN_DIE = """
import os, signal, sys
import numpy as np
from learner.learner import UpdateResult
from learner.service import MetricsLog
from memory_store.batch import BatchIds

log = MetricsLog(sys.argv[1])
for update in range(1, 8):
    ids = BatchIds(explorer_id=np.zeros(2, np.int64), trajectory=np.zeros(2, np.int64), slot=np.zeros(2, np.int64),
                   generation=np.ones(2, np.int64), step=np.array([update, 0]), frame=np.full(2, -1, np.int64),
                   weights_version=np.zeros(2, np.int64), newest=np.array([True, False]))
    log.log(UpdateResult("depth", update, 0.25, 0.01, ids), version=0, inserts=update)
os.kill(os.getpid(), signal.SIGKILL)          # no close, no flush at exit
"""


def test_rows_logged_before_a_sigkill_are_all_on_disk(tmp_path):
    done = subprocess.run([sys.executable, "-c", LOG_THEN_DIE, str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == -9, done.stderr[-2000:]
    updates = list(csv.DictReader(open(tmp_path / "metrics" / "learner.csv")))
    assert [int(row["update"]) for row in updates] == list(range(1, 8))
    replayed = list(csv.DictReader(open(tmp_path / "metrics" / "replay.csv")))
    assert [(int(row["update"]), int(row["step"])) for row in replayed] == [(u, s) for u in range(1, 8)
                                                                             for s in (u, 0)]
