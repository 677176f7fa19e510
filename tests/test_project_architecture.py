"""The package's shape: layers that point down, no import cycles, the public surface.

Layers, lowest first: ``files`` and ``dbn`` (variables, factors, two-slice
networks, contraction planning) <- ``models`` <- ``controllers`` <-
``inference`` and ``runs`` (records, stop reasons, run results, the clock)
<- ``em`` (the EM algorithm) <- ``planners`` (the planner protocol and the
planners) <- ``solver`` (settings, schedules, restarts, workers,
checkpoints, result files) <- ``cli``, ``plot``, ``draw``; the package root
gathers the public API.  A module may import its own layer or lower ones,
at module level: an import inside a function would hide a cycle.
"""

import ast
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest

import decpomdp as dp

PACKAGE = Path(dp.__file__).resolve().parent
LAYERS = {"files": 0, "lazy": 0, "dbn": 0, "models": 1, "controllers": 2, "inference": 3, "runs": 3, "em": 4, "planners": 5,
          "solver": 6, "cli": 7, "plot": 7, "draw": 7}
ROOT_LAYER = 8


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer(module: str) -> int:
    parts = module.split(".")
    return ROOT_LAYER if len(parts) == 1 else LAYERS[parts[1]]


def imports(path: Path):
    """``(imported decpomdp module, line, at module level)`` for every import in ``path``."""
    tree = ast.parse(path.read_text())
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            targets = [stem] + [f"{stem}.{a.name}" for a in node.names]
        else:
            continue
        for target in targets:
            if target == "decpomdp" or target.startswith("decpomdp."):
                yield target, node.lineno, id(node) in top


def graph() -> nx.DiGraph:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    g = nx.DiGraph()
    g.add_nodes_from(modules)
    for name, path in modules.items():
        for target, line, top in imports(path):
            while target not in modules:  # "from .x import function": the module x
                target = target.rsplit(".", 1)[0]
            if target != name:
                g.add_edge(name, target, line=line, top=top)
    return g


def third_party_imports(path: Path):
    """``(top-level package, line, at module level)`` for every import of another package in ``path``."""
    tree = ast.parse(path.read_text())
    top = {id(node) for node in tree.body}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module]
        else:
            continue
        for name in names:
            yield name.split(".")[0], node.lineno, id(node) in top


@pytest.mark.slow
def test_heavy_packages_load_only_when_used():
    """scipy and networkx only through decpomdp.lazy.lazy_module; the optional extras only inside
    the functions that use them (their ImportError names the extra)."""
    from decpomdp.lazy import HEAVY, OPTIONAL

    wrong = []
    for path in PACKAGE.rglob("*.py"):
        for package, line, top in third_party_imports(path):
            where = f"{path.relative_to(PACKAGE.parent)}:{line}"
            if package in HEAVY:
                wrong.append(f"{where} imports {package} (use lazy_module)")
            elif package in OPTIONAL and top:
                wrong.append(f"{where} imports the optional {package} at module level")
    assert not wrong, "; ".join(wrong)


@pytest.mark.slow
@pytest.mark.parametrize("module", ["decpomdp", "decpomdp.cli"])
def test_importing_the_package_loads_none_of_the_heavy_packages(module):
    from decpomdp.lazy import HEAVY, OPTIONAL

    code = f"import sys, {module}; print(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY + OPTIONAL!r})))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", f"import {module} loaded {done.stdout.strip()}"


@pytest.mark.slow
def test_every_module_is_in_a_layer():
    unknown = [m for m in graph() if len(m.split(".")) > 1 and m.split(".")[1] not in LAYERS]
    assert not unknown, f"modules outside the layers: {unknown}"


@pytest.mark.slow
def test_no_import_cycles():
    cycles = list(nx.simple_cycles(graph()))
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles[:5])


def upward_imports(g: nx.DiGraph) -> list:
    """The imports of ``g`` that point up the layers."""
    return [f"{a} -> {b} (line {d['line']})" for a, b, d in g.edges(data=True) if layer(b) > layer(a)]


@pytest.mark.slow
def test_imports_point_down_and_sit_at_module_level():
    g = graph()
    upward = upward_imports(g)
    assert not upward, "upward imports: " + ", ".join(upward)
    lazy = [f"{a} -> {b} (line {d['line']})" for a, b, d in g.edges(data=True) if not d["top"]]
    assert not lazy, "imports inside functions: " + ", ".join(lazy)


@pytest.mark.slow
@pytest.mark.parametrize("importer,imported", [
    ("decpomdp.em.run", "decpomdp.planners.base"),        # EM must not know the planners
    ("decpomdp.planners.periodic", "decpomdp.solver.schedules"),  # nor a planner the solver
    ("decpomdp.runs", "decpomdp.em.state"),               # nor the runs' vocabulary EM
    ("decpomdp.solver.solve", "decpomdp.cli"),            # nor the solver the command line
])
def test_an_import_across_the_folders_in_the_wrong_direction_is_caught(importer, imported):
    g = graph()
    assert importer in g and imported in g
    assert not upward_imports(g)
    g.add_edge(importer, imported, line=1, top=True)
    assert upward_imports(g) == [f"{importer} -> {imported} (line 1)"]


@pytest.mark.slow
def test_the_graph_sees_known_edges():
    """The walker itself: relative and absolute imports of modules and of names resolve to modules."""
    g = graph()
    assert g.has_edge("decpomdp.em.run", "decpomdp.em.mstep")
    assert g.has_edge("decpomdp.inference.plan", "decpomdp.inference.clusters")
    assert g.has_edge("decpomdp.models.flat", "decpomdp.dbn.contraction")
    assert g.has_edge("decpomdp", "decpomdp.em")
    assert g.has_edge("decpomdp.solver.restarts", "decpomdp.planners")
    assert g.has_edge("decpomdp.planners.em_starts", "decpomdp.em")


def test_public_api_by_role():
    m = dp.models.get("dectiger:3")
    assert (dp.Factor, dp.Variable, dp.Agent, dp.DecPOMDP) == (dp.dbn.Factor, dp.dbn.Variable, dp.models.Agent,
                                                              dp.models.DecPOMDP)
    assert m.n_agents == 3 and "dectiger" in dp.models.names()
    for name in ("load", "save", "FSC", "Controller", "JointPolicy", "random_policy", "evaluate", "simulate",
                 "solve", "e_step", "plan", "Settings", "ModelError", "FactorError", "PolicyError", "EngineError",
                 "SettingsError", "DpomdpParseError", "NdpomdpParseError", "CheckpointError", "EvaluationError",
                 "register_planner", "planner_names", "PlannerError"):
        assert name in dp.__all__ and hasattr(dp, name), name
    # No module is named after its package or after a function it holds.
    assert not (PACKAGE / "models" / "decpomdp.py").exists()
    assert callable(dp.inference.plan) and not hasattr(dp.inference, "messages") or not callable(
        dp.inference.messages)


@pytest.mark.parametrize("spec", ["dectiger:x", "nosuchmodel", "broadcast:2"])
def test_model_specs_fail_the_same_way_in_the_library_and_the_cli(spec, capsys):
    from decpomdp.cli import main

    with pytest.raises(dp.ModelError) as info:
        dp.models.get(spec)
    assert main(["info", spec]) == 2
    assert str(info.value) in capsys.readouterr().err
