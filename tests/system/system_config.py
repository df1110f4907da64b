"""Composing the project's config for in-process runs of macarons_launch.tasks.dispatch, and run
folders made without Ray for the tests of what a launch accepts."""

from pathlib import Path

from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[2]


def compose_config(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        return compose("config", overrides=list(overrides))


def run_command(*overrides):
    """dispatch as `python launch.py <overrides>` runs it: with the overrides as the
    command line's (a resume reads its overrides as changes to the run's own command)."""
    from macarons_launch.tasks import dispatch

    return dispatch(compose_config(*overrides), overrides=list(overrides))


RUN = ("preset=tiny", "explorer.steps=3", "train.progress=false", "train.log_coverage=false")


def make_run(folder):
    """A run folder as a first launch of RUN leaves it (config.yaml, overrides.yaml, its memory,
    one finished trajectory counted), made without Ray: a resume with budget.trajectories=1 then
    stops at once ("budget already reached")."""
    from omegaconf import OmegaConf

    from macarons_launch.config import plain_config
    from macarons_launch.memory import open_memory
    from macarons_launch.run_folder import OVERRIDES
    from macarons_launch.recorder import write_run_state
    from macarons_launch.plan import plan_of

    line = [*RUN, f"run_dir={folder}"]
    plain = plain_config(compose_config(*line))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(plain)))
    (folder / OVERRIDES).write_text(OmegaConf.to_yaml(OmegaConf.create(line)))
    open_memory(plan_of(plain, folder, False, "train"), "train")
    write_run_state(folder, {0: 1})
    return folder


def snapshot(folder):
    """Every file under folder with its bytes (to show that a refused launch changed nothing)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


class LocalLink:
    """The learner as an explorer sees it, without Ray: always ready, version 0."""

    def __init__(self, models):
        from models.networks import Networks

        self.weights_dicts = Networks.fresh(models, 0).state_dicts()

    def status(self):
        return {"version": 0, "may_insert": True}

    def weights(self):
        return 0, self.weights_dicts
