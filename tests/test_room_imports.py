"""Which room may import which (every import statement, those inside functions included): the
explorers, the learner and the evaluation stand on models/, memory_store/, scenes/ and the
contracts in macarons_contracts/, never on each other, and no room's modules import in a circle."""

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
