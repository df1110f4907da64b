"""Which room may import which (every import statement, those inside functions included): the
explorers, the learner and the evaluation stand on models/, memory_store/, scenes/ and the
contracts in macarons_contracts/, never on each other, and no room's modules import in a circle. Only the
launch layer (macarons_launch/, launch.py) reads Hydra: the rooms get plain dicts and never import hydra or
omegaconf."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("macarons_config", "scenes", "models", "macarons_contracts", "memory_store", "workers", "learner",
         "evaluation", "macarons_launch")
OURS = set(ROOMS) | {"launch"}
# What each room may import of ours besides itself.
ALLOWED = {
    "macarons_config": set(),
    "scenes": {"macarons_config"},
    "models": {"macarons_config"},
    "memory_store": {"macarons_config"},
    "macarons_contracts": {"macarons_config", "scenes", "memory_store"},
    "workers": {"macarons_config", "scenes", "models", "memory_store", "macarons_contracts"},
    "learner": {"macarons_config", "scenes", "models", "memory_store", "macarons_contracts"},
    "evaluation": {"macarons_config", "scenes", "models", "macarons_contracts"},
    # The launch wiring may import every room, never the entry point launch.py.
    "macarons_launch": {"macarons_config", "scenes", "models", "macarons_contracts", "memory_store", "workers",
                        "learner", "evaluation"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for room in ROOMS:
        for path in (ROOT / room).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


# Hydra's packages: only the launch layer imports them; it hands every room plain dicts.
HYDRA = ("hydra", "omegaconf")


def _imported_names(path: Path) -> set[str]:
    """Every module name an import statement of the file names (relative imports as written)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.add(node.module)
    return names


def _imports(module: str, path: Path, modules) -> set[str]:
    """The modules of ours that `module` imports (the deepest module an import names)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            names |= {f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names}
    found = set()
    for name in names:
        while name and name not in modules and name not in OURS:
            name = name.rpartition(".")[0]
        if name and name != module:
            found.add(name)
    return found


@pytest.fixture(scope="module")
def graph():
    modules = _modules()
    return {module: _imports(module, path, modules) for module, path in modules.items()}


def test_each_room_imports_only_the_rooms_it_stands_on(graph):
    wrong = sorted(f"{module} imports {target}" for module, targets in graph.items() for target in targets
                   if target.split(".")[0] != module.split(".")[0]
                   and target.split(".")[0] not in ALLOWED[module.split(".")[0]])
    assert not wrong, wrong


def test_no_module_of_the_rooms_imports_in_a_circle(graph):
    state: dict[str, int] = {}
    circles = []

    def visit(module, path):
        state[module] = 1
        for target in sorted(graph.get(module, ())):
            if state.get(target) == 1:
                circles.append(path[path.index(target):] + [target])
            elif target in graph and target not in state:
                visit(target, path + [target])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not circles, circles


def test_no_room_imports_hydra_or_omegaconf():
    modules = _modules()
    wrong = sorted(f"{module} imports {name}" for module, path in modules.items()
                   if module.split(".")[0] != "macarons_launch"
                   for name in _imported_names(path) if name.split(".")[0] in HYDRA)
    assert not wrong, wrong
    # The check finds what it looks for: the launch layer does import omegaconf.
    assert any(name.split(".")[0] == "omegaconf" for name in _imported_names(modules["macarons_launch.config"]))
