"""Which weights the learned policies of `task=evaluate` fly with, checked before any scene is
built and said in the console and in results.json.

The trained variants (`macarons`, `macarons_perfect_depth`) use `evaluation.weights` when it is
given (a weights file or a learner checkpoint, relative to the working directory), else the
weights that ship with the repository, `evaluation.shipped_weights` (conf/task/evaluate.yaml:
`weights/macarons-<preset>.pt`, relative to the repository). The untrained controls
(`macarons_untrained`, `macarons_perfect_depth_untrained`) use fresh networks seeded with the
top-level `seed` and need no file: the difference between a trained variant and its control is
what learning adds.

Each trajectory file of a learned policy records what it flew with (weights_record): the trained
variants the weights file's path and sha256, the controls that they were untrained and their seed;
a resumed evaluation reuses a trained variant's file only if its sha256 is the current file's
(evaluation/reuse.py).

`macarons` is the RGB-only policy: a weights file that records a stage of the perfect_depth track
(macarons_contracts/training_record.py; a file from before the record reads as one stage of its
metadata's track) is refused for it, naming the file and the stage, unless
`evaluation.allow_perfect_depth_stages=true` (to evaluate older files for the tables they made);
then the run says so in a warning.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from macarons_config.errors import ConfigError
from macarons_config.paths import portable_path
from macarons_contracts.training_record import TrainingRecordError, TrainingStage, stages_of
from scenes.identity import file_sha256

REPOSITORY = Path(__file__).resolve().parents[1]
# Each trained learned policy and its untrained control.
CONTROLS = {"macarons": "macarons_untrained",
            "macarons_perfect_depth": "macarons_perfect_depth_untrained"}
TRAINED_POLICIES = tuple(CONTROLS)
UNTRAINED_POLICIES = tuple(CONTROLS.values())
# The trained variant whose planner reads the depth network's output.
RGB_POLICIES = ("macarons", "macarons_untrained")


@dataclass(frozen=True)
class WeightsChoice:
    """The weights of the trained learned policies.

    path: absolute path of the file; origin: "evaluation.weights" (given) or "shipped" (the
    repository's file, evaluation.weights not given); metadata: what the file says trained it
    (None for a learner checkpoint or a bare state-dict file); sha256: the file's hex digest
    when it was checked (what each trajectory file of a trained policy records)."""

    path: str
    origin: str
    metadata: dict | None = None
    sha256: str | None = None


def weights_path(given: str | None, shipped: str | None) -> tuple[Path, str]:
    """(absolute path, origin) of the trained policies' weights."""
    if given is not None:
        return Path(given).expanduser().resolve(), "evaluation.weights"
    if shipped is None:
        raise ConfigError("evaluation.weights", "is not given and no evaluation.shipped_weights is "
                                                "configured: pass evaluation.weights=<weights file or checkpoint>")
    path = Path(shipped).expanduser()
    return (path if path.is_absolute() else REPOSITORY / path).resolve(), "shipped"


def how_to_get(path: Path, preset: str | None) -> str:
    preset = preset or "cpu"
    return (f"the weights that ship with the repository are {path}; get them with a checkout of the "
            f"repository that includes them, or train and export them: `python launch.py preset={preset}`, then "
            f"`python -m learner.export_weights <run folder>/checkpoints/latest.pt {path}`. Or pass "
            f"evaluation.weights=<weights file or learner checkpoint>, or evaluate the untrained controls "
            f"{list(UNTRAINED_POLICIES)}, which need no file")


def choose_weights(given: str | None, shipped: str | None, models, preset: str | None) -> WeightsChoice:
    """The trained policies' weights, loaded once to check that they fit the configured models.

    Raises ConfigError (key evaluation.weights) for a missing file, an unreadable one, or one
    that does not fit the configured preset (the mismatching keys and shapes named)."""
    from models.networks import Networks

    path, origin = weights_path(given, shipped)
    if not path.is_file():
        if origin == "shipped":
            raise ConfigError("evaluation.weights", "is not given, and the shipped weights are missing: "
                              + how_to_get(path, preset))
        raise ConfigError("evaluation.weights", f"names a file that does not exist: {path}")
    try:
        nets = Networks.load(path, models, preset)
    except (ValueError, FileNotFoundError) as error:
        raise ConfigError("evaluation.weights", str(error)) from error
    try:
        stages_of(nets.metadata, str(path))
    except TrainingRecordError as error:
        raise ConfigError("evaluation.weights", str(error)) from error
    return WeightsChoice(path=str(path), origin=origin, metadata=nets.metadata, sha256=file_sha256(path))


def policy_stages(name: str, choice: WeightsChoice | None) -> tuple[TrainingStage, ...] | None:
    """The training stages behind learned policy `name`: () for an untrained control (nothing
    seen), the weights file's for a trained one (one unrecorded stage when there is no checked
    file), None for a policy that does not learn."""
    if name in UNTRAINED_POLICIES:
        return ()
    if name not in TRAINED_POLICIES:
        return None
    if choice is None:
        return stages_of(None, "weights not checked")
    return stages_of(choice.metadata, choice.path)


def perfect_depth_stages(choice: WeightsChoice) -> list[tuple[int, TrainingStage]]:
    """(number from 1, stage) of each perfect_depth stage of the file."""
    stages = stages_of(choice.metadata, choice.path)
    return [(number, stage) for number, stage in enumerate(stages, 1) if stage.track == "perfect_depth"]


def check_rgb_policy(choice: WeightsChoice, allowed: bool) -> None:
    """`macarons` flies only files whose every stage is of the RGB track; ConfigError naming the
    file and the first perfect_depth stage otherwise, unless allowed."""
    found = perfect_depth_stages(choice)
    if found and not allowed:
        number, stage = found[0]
        total = len(stages_of(choice.metadata, choice.path))
        raise ConfigError("evaluation.weights", f"{choice.path}: stage {number} of {total} ({stage.describe()}) "
                                                f"trained on the perfect_depth track, and `macarons` is the RGB-only "
                                                f"policy: fly that file as macarons_perfect_depth, or pass "
                                                f"evaluation.allow_perfect_depth_stages=true to evaluate it as "
                                                f"macarons anyway (older files, for the tables they made)")


def weights_record(name: str, config) -> dict | None:
    """The `weights` record of a trajectory file of policy `name` (config: an EvaluationConfig):
    a trained policy's {"path", "sha256"} of the file it flies with; an untrained control's
    {"path": None, "sha256": None, "untrained": True, "seed"} (fresh networks of that seed);
    None for the other policies (no record)."""
    if name in UNTRAINED_POLICIES:
        return {"path": None, "sha256": None, "untrained": True, "seed": int(config.seed)}
    if name not in TRAINED_POLICIES:
        return None
    choice = config.weights_used
    if choice is not None and choice.sha256 is not None:
        return {"path": choice.path, "sha256": choice.sha256}
    # A config built without from_cfg (tests, tools): the file the planner loads, if any.
    path = config.planner.weights if config.planner is not None else config.weights
    exists = path is not None and Path(path).is_file()
    return {"path": None if path is None else portable_path(path), "sha256": file_sha256(path) if exists else None}


def learned_policies(config) -> dict:
    """Per learned policy of config (an EvaluationConfig): its weights, where they come from,
    which depth it perceives with, and what trained the file; for results.json."""
    from models.weights_file import describe

    out = {}
    choice = config.weights_used
    for name in config.policies:
        if name in TRAINED_POLICIES:
            # A config built with from_dict (tests, tools) has no checked file: say so.
            path, origin, metadata = ((choice.path, choice.origin, choice.metadata) if choice is not None
                                      else (config.weights, "not checked (config built without from_cfg)", None))
            out[name] = {"trained": True, "weights": None if path is None else portable_path(path), "origin": origin,
                         "trained_by": describe(metadata), "metadata": metadata, "control": CONTROLS[name]}
        elif name in UNTRAINED_POLICIES:
            out[name] = {"trained": False, "weights": None, "origin": f"fresh (seed {config.seed})",
                         "control_of": next(k for k, v in CONTROLS.items() if v == name)}
        else:
            continue
        out[name]["depth"] = "network" if name in RGB_POLICIES else "ground_truth"
        if name in TRAINED_POLICIES:
            out[name]["stages"] = [stage.as_record() if stage.recorded else {"recorded": False, "track": stage.track}
                                   for stage in policy_stages(name, choice)]
        note = perfect_depth_note(name, choice)
        if note:
            out[name]["note"] = note
    return out


def perfect_depth_note(name: str, choice: WeightsChoice | None) -> str | None:
    """What `macarons` flying perfect-depth stages (evaluation.allow_perfect_depth_stages=true)
    says in the console and results: which stages, and that its planner is then not RGB-only."""
    if name != "macarons" or choice is None:
        return None
    found = perfect_depth_stages(choice)
    if not found:
        return None
    said = "; ".join(f"stage {number} ({stage.describe()})" for number, stage in found)
    return (f"evaluation.allow_perfect_depth_stages=true: {portable_path(choice.path)} has perfect_depth stages, "
            f"so this `macarons` is not the RGB-only policy: {said}")


def announcements(config) -> list[str]:
    """Console lines: which weights each learned policy flies with, and a missing control."""
    lines = []
    for name, entry in learned_policies(config).items():
        if entry["trained"]:
            said = ("evaluation.weights not given, using the shipped weights" if entry["origin"] == "shipped"
                    else "weights from evaluation.weights")
            lines.append(f"{name}: {said} {entry['weights']} ({entry['trained_by']})")
            if CONTROLS[name] not in config.policies:
                lines.append(f"{name}: note: its untrained control {CONTROLS[name]} is not evaluated; add it "
                             f"to the policy list to see what learning adds")
        else:
            lines.append(f"{name}: untrained control, freshly initialised networks (seed {config.seed})")
        if entry.get("note"):
            lines.append(f"{name}: warning: {entry['note']}")
    return lines


def learning_gains(summary: dict, policies: Sequence[str]) -> dict:
    """For each trained policy evaluated beside its control: AUC trained minus untrained, per
    scene (scenes where both flew) and averaged over those scenes."""
    out: dict[str, Any] = {}
    for trained, control in CONTROLS.items():
        if trained not in policies or control not in policies:
            continue
        per_scene = {scene: entry[trained]["auc_mean"] - entry[control]["auc_mean"]
                     for scene, entry in summary["scenes"].items() if trained in entry and control in entry}
        if per_scene:
            out[trained] = {"control": control, "auc_gain_per_scene": per_scene,
                            "auc_gain_mean_over_scenes": float(sum(per_scene.values()) / len(per_scene))}
    return out
