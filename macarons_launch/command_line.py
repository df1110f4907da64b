"""The command line of launch.py, before Hydra reads it: the shorthands Hydra cannot express
(expand_aliases), and Hydra's refusals of an override turned into configuration errors
(command_line_error)."""

from __future__ import annotations

from macarons_launch.config import CONF


def expand_aliases(argv: list[str]) -> list[str]:
    """Command-line shorthands Hydra cannot express: ``memory=<path>`` names the memory to
    use (``memory.url=<path>``), since ``memory`` itself is the preset's section of the
    memory store's settings. A dict value (``memory={...}``) is left to Hydra. And
    ``resume=<an evaluation's folder>`` without ``task=`` composes as that evaluation's task
    (``task=evaluate`` added), so that its keys (``policy=[...]``) may be set."""
    expanded = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and key in ("memory", "+memory", "++memory") and value and not value.startswith("{"):
            arg = f"memory.url={value}"
        expanded.append(arg)
    resumed = [value for key, sep, value in (arg.partition("=") for arg in expanded) if sep and key == "resume"]
    if resumed and not any(arg.partition("=")[0] in ("task", "+task", "++task") for arg in expanded):
        if _saved_task(resumed[-1]) == "evaluate":
            expanded.append("task=evaluate")
    return expanded


def _saved_task(folder: str) -> str | None:
    """The task_name of the run folder's config.yaml, None when there is none to read."""
    from pathlib import Path

    from omegaconf import OmegaConf

    saved = Path(folder).expanduser() / "config.yaml"
    try:
        return OmegaConf.load(saved).get("task_name") if saved.is_file() else None
    except Exception:                          # unreadable: the launch itself says so
        return None


def command_line_error(argv: list[str]) -> str | None:
    """Hydra's refusal of an override (an unknown key, an unknown group option, bad syntax), or
    None. Hydra itself reports those with exit status 1 once it runs; composing the overrides
    first gives them exit status 2, as every other configuration error. Each value of a sweep
    (`-m a=1,2`) is composed; `hydra` settings and Hydra's own flags are left to Hydra."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if any(arg.startswith("-") and arg not in ("-m", "--multirun") for arg in argv):
        return None
    lines = [arg for arg in argv if not arg.startswith("-")]
    try:
        parsed = [o for o in OverridesParser.create().parse_overrides(lines)
                  if not o.key_or_group.startswith("hydra")]
        choices = []
        for override in parsed:
            if not override.is_sweep_override():
                choices.append([override.input_line])
                continue
            try:
                values = list(override.sweep_string_iterator())
            except Exception:                  # an interval (a sweeper's search space): any number
                values = ["null"]
            choices.append([f"{override.get_key_element()}={value}" for value in values])
        first = [options[0] for options in choices]
        variants = [first] + [first[:i] + [option] + first[i + 1:]
                              for i, options in enumerate(choices) for option in options[1:]]
        with initialize_config_dir(config_dir=str(CONF), version_base=None):
            for variant in variants:
                try:
                    compose("config", overrides=variant)
                except (HydraException, OmegaConfBaseException) as error:
                    return _with_suggestion(str(error), variant, compose)
    except (HydraException, OmegaConfBaseException) as error:
        return str(error)
    return None


def _with_suggestion(message: str, variant: list[str], compose) -> str:
    """Hydra's refusal, in our words where it is a key typo: Hydra would advise `+key=...`, which
    adds the typo to the config; we name the known keys beside it and the closest one."""
    import difflib
    import re

    from omegaconf import OmegaConf

    unknown_key = re.match(r"Could not override '([^']+)'", message)
    if unknown_key:
        key = unknown_key.group(1)
        rest = [line for line in variant if line.split("=", 1)[0].lstrip("+~") != key]
        try:
            node = OmegaConf.to_container(compose("config", overrides=rest), resolve=False)
        except Exception:                          # another override is wrong too: Hydra's words
            return message
        parts, walked = key.split("."), []
        while parts and isinstance(node, dict) and parts[0] in node:
            walked.append(parts.pop(0))
            node = node[walked[-1]]
        if not parts or not isinstance(node, dict):
            return message
        where = ".".join(walked)
        known = sorted(str(k) for k in node)
        close = difflib.get_close_matches(parts[0], known, n=1)
        hint = f"; did you mean {'.'.join([*walked, close[0]])}?" if close else ""
        return (f"config key {key!r}: unknown key {parts[0]!r} in {where or 'the config'} "
                f"(known: {', '.join(known)}){hint}")
    missing_option = re.search(r"Could not find '([^'/]+)/([^']+)'", message)
    if missing_option:
        group, option = missing_option.groups()
        options = sorted(p.stem for p in (CONF / group).glob("*.yaml"))
        close = difflib.get_close_matches(option, options, n=1)
        if close:
            return f"{group}={option}: no such {group} (did you mean {group}={close[0]}?)\n{message}"
    return message
