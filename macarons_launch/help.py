"""`python launch.py --help`: the project's own help first (the tasks, the policies, the presets,
the scene groups, examples), read from conf/ and the evaluation's policy list so that it stays
true; Hydra's list of config groups follows it (conf/config.yaml, hydra.help)."""

from __future__ import annotations

from macarons_launch.config import CONF

TASKS = {
    "train": "online self-supervised training: explorers fly, one learner replays the shared memory (default)",
    "replay": "train the learner on an existing memory, no explorers (memory=<path>)",
    "evaluate": "ground-truth coverage benchmark of the policies on the scenes, frozen weights",
}
PRESETS = {
    "tiny": "for tests: small images, small networks, seconds per trajectory",
    "cpu": "trainable in hours on a 2-core machine (default)",
    "paper": "the paper's sizes, for GPU clusters",
}
EXAMPLES = (
    ("python launch.py", "train on the procedural scenes (cpu preset, one explorer)"),
    ("python launch.py workers=4", "four explorers, each on its own scenes"),
    ("python launch.py resume=<run folder>", "continue a run from its memory and checkpoint"),
    ("python launch.py task=replay memory=<run>/memory.zarr", "replay a memory, no explorers"),
    ("python launch.py -m replay.depth=1,5 margin=arctan,linear", "a sweep, one job per combination"),
    ("python launch.py track=perfect_depth", "the perfect-depth ablation (MACARONS-NBV)"),
    ("python launch.py task=evaluate scene=monuments 'policy=[random,volumetric,oracle,macarons]'",
     "the learned planner against the baselines"),
    ("python launch.py task=evaluate scene=files 'scene.files=[my.glb]'", "evaluate on your own mesh"),
    ("python launch.py scene=files 'scene.files=[my.glb]' learner.initial_weights=weights/macarons-cpu.pt",
     "keep learning on your own scene, from RGB"),
    ("python launch.py preset=tiny budget.trajectories=1", "a run of a minute or two"),
)


def _first_sentence(path) -> str:
    """The first sentence of a config file's leading comment."""
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        if not line.startswith("# @package"):
            lines.append(line.lstrip("# ").strip())
    text = " ".join(lines)
    end = text.find(". ")
    text = text if end < 0 else text[:end + 1]
    return text if len(text) <= 84 else text[:81] + "..."


def project_help() -> str:
    from evaluation.config import POLICIES

    width = 32
    out = ["MACARONS: a camera that learns, from RGB alone, to explore a scene and reconstruct it",
           "(Guédon et al., CVPR 2023), as a distributed training system. README.md and docs/ say more.",
           "", "usage: python launch.py [key=value ...] [-m key=a,b ...] [--help]", "", "tasks (task=...):"]
    out += [f"  {name:{width}s}{what}" for name, what in TASKS.items()]
    out += ["", "presets (preset=...):"]
    presets = sorted(p.stem for p in (CONF / "preset").glob("*.yaml"))
    out += [f"  {name:{width}s}{PRESETS.get(name, '')}" for name in presets]
    out += ["", "scene groups (scene=...):"]
    out += [f"  {p.stem:{width}s}{_first_sentence(p)}" for p in sorted((CONF / "scene").glob("*.yaml"))]
    out += ["", "policies of task=evaluate (policy=[a,b,...]):", "  " + ", ".join(POLICIES),
            "", "tracks (track=...):", f"  {'rgb':{width}s}MACARONS: depth from the depth network, RGB only (default)",
            f"  {'perfect_depth':{width}s}the ablation: explorers perceive the renderer's depth", "", "examples:"]
    for command, what in EXAMPLES:
        out += [f"  {command}", f"      {what}"]
    out += ["", "python launch.py --cfg job prints the whole composed config; Hydra's groups follow.", ""]
    return "\n".join(out)
