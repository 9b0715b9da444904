"""The package's rooms: what a library import pulls in, where the config system starts, no import circles."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import airobject_pyg

PACKAGE = Path(airobject_pyg.__file__).resolve().parent
LIBRARY = [
    "airobject_pyg.nn",
    "airobject_pyg.features",
    "airobject_pyg.graphs",
    "airobject_pyg.sequence",
    "airobject_pyg.data",
    "airobject_pyg.eval",
    "airobject_pyg.inference",
]


@pytest.mark.parametrize("module", LIBRARY)
def test_a_library_import_loads_no_config_system(module):
    code = f"import sys, {module}; print(sorted({{m.split('.')[0] for m in sys.modules}} & {{'omegaconf', 'hydra'}}))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[]"


def test_the_config_edge_registers_the_resolvers_the_configs_use():
    from airobject_pyg.config import CONFIG_DIR, register_resolvers
    from airobject_pyg.nn.encoder import GAT_DEFAULTS

    register_resolvers()  # idempotent
    cfg = OmegaConf.create({"dir": "${package_dir:}", "heads": "${gat_default:heads}"})
    assert cfg.dir == str(PACKAGE) and cfg.heads == GAT_DEFAULTS["heads"]
    assert (CONFIG_DIR / "train.yaml").is_file()


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports anywhere in its body (at the top or inside a function), leaving
    out imports under ``if TYPE_CHECKING``."""
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        tree = ast.parse(path.read_text())
        typing_only = {
            id(inner)
            for node in ast.walk(tree)
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for inner in ast.walk(node)
        }
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        edges = set()
        for node in ast.walk(tree):
            if id(node) in typing_only:
                continue
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name in files}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[: len(here) - node.level + 1] + ([base] if base else []))
                for alias in node.names:
                    target = f"{base}.{alias.name}"
                    edges |= {target} if target in files else ({base} if base in files else set())
        graph[name] = edges - {name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_two_modules_import_each_other():
    graph = import_graph()
    assert "airobject_pyg.nn.encoder" in graph["airobject_pyg.nn.inference_encoder"]  # the copy reads the model
    assert cycles(graph) == []


def test_the_cycle_finder_finds_a_lazy_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


ENTRY_POINTS = ("train", "evaluate", "extract", "report", "track", "memory", "track_eval")


def test_no_module_imports_an_entry_point():
    """The entry points stay thin and apart: none imports another, and no library module imports one."""
    graph = import_graph()
    entries = {f"airobject_pyg.{name}" for name in ENTRY_POINTS}
    assert entries <= set(graph)
    assert {module: deps & entries for module, deps in graph.items() if deps & entries} == {}
