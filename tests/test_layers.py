"""The layers of docs/DESIGN.md, read from the source's imports (function-level ones too)."""

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# Bottom up: a module may import its own group and the groups of lower layers only.
LAYERS = [
    # crobo: the package root, whose load_encoder is a lazy alias
    {"errors", "figures", "crobo"},
    {"data", "envs", "precision"},
    {"models", "datasets"},
    {"config"},
    {"runs"},
    {"hub"},  # reading hub folders; crobo.encoders builds the ViT from them
    {"encoders", "training"},
    {"evaluation"},  # with its bc sub-package: report shows BC tables, BC may use common's helpers
    {"hub_card"},  # a hub folder's model card, with the run's probe figures
    {"hub_export"},  # writing hub folders
    {"command"},
    {"cli"},  # routes to the command modules by name, importing them when a command runs
    {"__main__"},
]
LAYER_OF = {group: i for i, groups in enumerate(LAYERS) for group in groups}


def modules() -> dict[str, Path]:
    found = {}
    for path in (SRC / "crobo").rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                assert node.level == 0, f"{path}: relative import"
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in mods and t != name}
    return graph


def group(module: str) -> str:
    parts = module.split(".")[1:]
    if not parts:
        return "crobo"
    return parts[0]


def test_every_module_has_a_layer_and_imports_only_below_it():
    graph = import_graph()
    assert {group(m) for m in graph} <= set(LAYER_OF), "a new package: give it a layer here"
    upward = [
        (m, d)
        for m, deps in graph.items()
        for d in deps
        if group(m) != group(d) and group(m) != "crobo" and LAYER_OF[group(d)] >= LAYER_OF[group(m)]
    ]
    assert upward == []
    # the contract the issue named: the pre-training data, the models and the encoder API never
    # reach into training
    assert not any(
        d.startswith("crobo.training")
        for m, deps in graph.items()
        if m.startswith(("crobo.data", "crobo.models")) or m == "crobo.encoders"
        for d in deps
    )


def test_no_import_circle_between_modules():
    graph = import_graph()
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            assert state.get(d) != 1, "import circle: " + " -> ".join(path + [m, d])
            if d not in state:
                visit(d, path + [m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
