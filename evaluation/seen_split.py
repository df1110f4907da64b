"""Seen and unseen scenes, as in the paper's Table 1: for each learned policy, every scene of an
evaluation is "seen" when a training stage of its weights file names it (macarons_contracts/
training_record.py; file scenes matched by sha256, procedural ones by family and seed:
scenes/identity.py), else "unseen"; an untrained control has seen nothing. A file whose record
misses a stage (a file from before the record, a learner checkpoint) marks the scenes its
recorded stages do not name "unknown": they may have been trained on.

Each policy's mean AUC over its seen, unseen and all scenes (and the unknown ones, when there are
any). A learned policy is averaged over its own split; the baselines (random, volumetric, oracle)
over the split of the headline learned policy, `macarons` (`macarons_perfect_depth` when
`macarons` is not evaluated), so that their row compares with it scene for scene.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from evaluation.learned_weights import TRAINED_POLICIES, UNTRAINED_POLICIES, WeightsChoice, policy_stages
from macarons_contracts.training_record import TrainingStage
from scenes.identity import SceneIdentity

MARKS = ("seen", "unseen", "unknown")
# The learned policy whose split the baselines are averaged over, the first evaluated of these.
HEADLINE = ("macarons", "macarons_perfect_depth")


def scene_marks(stages: Sequence[TrainingStage], identities: Mapping[str, SceneIdentity | None],
                scene_names: Sequence[str]) -> dict[str, str]:
    """Scene name -> "seen" | "unseen" | "unknown" for a learned policy trained by `stages` (()
    for an untrained control); identities: scene name -> its identity (a missing one: unknown)."""
    known = {scene.key for stage in stages if stage.scenes is not None for scene in stage.scenes}
    partial = any(stage.scenes is None for stage in stages)
    marks = {}
    for name in scene_names:
        identity = identities.get(name)
        if identity is not None and identity.key in known:
            marks[name] = "seen"
        elif stages and (partial or identity is None):
            marks[name] = "unknown"
        else:
            marks[name] = "unseen"
    return marks


def split_means(summary: dict, policies: Sequence[str], choice: WeightsChoice | None,
                identities: Mapping[str, SceneIdentity | None]) -> dict:
    """{"headline": the learned policy the baselines follow (None: none evaluated), "policies":
    {policy: {"split_of", "marks", "seen" / "unseen" / "unknown" / "all": {"auc_mean" (None when
    no scene), "scenes": [names]}}}} from summarise()'s per-scene AUC means."""
    scene_names = list(summary["scenes"])
    learned = {policy: scene_marks(policy_stages(policy, choice), identities, scene_names)
               for policy in policies if policy in TRAINED_POLICIES or policy in UNTRAINED_POLICIES}
    headline = next((policy for policy in HEADLINE if policy in policies), None)
    out = {}
    for policy in policies:
        split_of = policy if policy in learned else headline
        marks = learned[split_of] if split_of is not None else {name: "unknown" for name in scene_names}
        aucs = {name: summary["scenes"][name][policy]["auc_mean"] for name in scene_names
                if policy in summary["scenes"][name]}
        entry = {"split_of": split_of, "marks": {name: marks[name] for name in aucs}}
        for group in (*MARKS, "all"):
            names = [name for name in aucs if group == "all" or marks[name] == group]
            entry[group] = {"auc_mean": float(np.mean([aucs[name] for name in names])) if names else None,
                            "scenes": names}
        out[policy] = entry
    return {"headline": headline, "policies": out}


def split_table(split: dict, policies: Sequence[str]) -> str:
    """Markdown: mean AUC over seen / unseen / all scenes per policy (rows), then which scenes each
    trained learned policy has seen; empty when there is nothing to split by."""
    entries = split["policies"]
    if not any(policy in TRAINED_POLICIES or policy in UNTRAINED_POLICIES for policy in entries):
        return ""
    groups = ["seen", "unseen"] + (["unknown"] if any(entries[p]["unknown"]["scenes"] for p in entries) else [])
    lines = ["| policy | split of | " + " | ".join(groups) + " | all |",
             "| --- | --- | " + " | ".join("---" for _ in groups) + " | --- |"]
    for policy in policies:
        if policy not in entries:
            continue
        entry = entries[policy]
        cells = []
        for group in (*groups, "all"):
            mean, count = entry[group]["auc_mean"], len(entry[group]["scenes"])
            cells.append("-" if mean is None else f"{mean:.3f} ({count})")
        lines.append(f"| {policy} | {entry['split_of'] or '-'} | " + " | ".join(cells) + " |")
    trained = [policy for policy in policies if policy in TRAINED_POLICIES and policy in entries]
    if trained:
        scene_names = list(dict.fromkeys(name for policy in trained for name in entries[policy]["marks"]))
        lines += ["", "| scene | " + " | ".join(trained) + " |", "| --- | " + " | ".join("---" for _ in trained) + " |"]
        for name in scene_names:
            lines.append(f"| {name} | " + " | ".join(entries[p]["marks"].get(name, "-") for p in trained) + " |")
    return "\n".join(lines) + "\n"
