"""The package's layout (design notes): data flows one way. Each subpackage imports only the layers below it
(model <- planning <- bench <- studies; files and codegen beside), nothing outside flexsym/cli imports the command
line, the imports (at the top or inside functions) form no cycle, and `import flexsym` loads no heavy library."""

import ast
import subprocess
import sys
from pathlib import Path

import flexsym

ROOT = Path(flexsym.__file__).resolve().parent

BASE = {"flexsym", "flexsym.errors", "flexsym.paper", "flexsym.version"}
MAY_IMPORT = {  # package -> the packages (and top-level modules) its modules may import, itself included
    "flexsym.model": {"flexsym.model"},
    "flexsym.files": {"flexsym.files", "flexsym.model.arm"},
    "flexsym.planning": {"flexsym.planning", "flexsym.model", "flexsym.files"},
    "flexsym.bench": {"flexsym.bench", "flexsym.planning", "flexsym.model", "flexsym.files"},
    "flexsym.studies": {"flexsym.studies", "flexsym.bench", "flexsym.planning", "flexsym.model", "flexsym.files"},
    "flexsym.codegen": {"flexsym.codegen", "flexsym.bench", "flexsym.planning", "flexsym.model", "flexsym.files"},
    "flexsym.plots": {"flexsym.plots", "flexsym.studies", "flexsym.bench", "flexsym.planning", "flexsym.model",
                      "flexsym.files"},
}
HEAVY = ("casadi", "sympy", "matplotlib", "xarray", "dask", "distributed", "sklearn", "control", "numba", "pysindy")


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Module -> the flexsym modules it imports anywhere in its body (a `from a.b import c` counts as a.b, or as
    a.b.c when that is a module)."""
    files = {_module(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                deps |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in files else node.module
                         for a in node.names}
        graph[name] = {d for d in deps if d in files and d != name}
    return graph


def _within(module: str, packages: set[str]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def test_every_subpackage_imports_only_the_layers_below_it() -> None:
    graph = _imports()
    offenders = {}
    for module, deps in graph.items():
        package = next((p for p in MAY_IMPORT if _within(module, {p})), None)
        if package is None:
            continue
        bad = sorted(d for d in deps if d not in BASE and not _within(d, MAY_IMPORT[package]))
        if bad:
            offenders[module] = bad
    assert not offenders, offenders


def test_every_module_belongs_to_a_layer() -> None:
    """A new top-level module is a decision about the house: it must be named here (or put in a subpackage)."""
    top = {m for m in _imports() if m.count(".") == 1 and m not in MAY_IMPORT and not m.startswith("flexsym.cli")}
    assert top <= {"flexsym.api", "flexsym.demo", "flexsym.errors", "flexsym.paper", "flexsym.version"} | set(
        MAY_IMPORT), top


def test_every_subpackage_says_what_it_owns_and_may_import() -> None:
    for package in MAY_IMPORT:
        doc = ast.get_docstring(ast.parse((ROOT / package.split(".")[1] / "__init__.py").read_text()))
        assert doc and ("May import" in doc or "may import" in doc), package


def test_nothing_outside_the_cli_imports_it() -> None:
    offenders = {m: sorted(d for d in deps if d.startswith("flexsym.cli"))
                 for m, deps in _imports().items() if not m.startswith("flexsym.cli")}
    assert not {m: d for m, d in offenders.items() if d}


def test_no_import_cycles() -> None:
    graph = _imports()
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, cycles


def _loaded_after(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", f"{code}\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, timeout=120).stdout.split()
    return sorted({m.split(".")[0] for m in out} & set(HEAVY))


def test_import_flexsym_loads_no_heavy_library() -> None:
    assert _loaded_after("import flexsym") == []


def test_the_everyday_names_load_no_heavy_library() -> None:
    """An arm, its modes, a plan and its torque, a record: what a notebook does first needs numpy and scipy only."""
    code = ("import math, flexsym as fx\narm = fx.preset('dma')\nfx.modes(arm, 3)\n"
            "fx.plan(arm, math.pi, 2.2).tau_d([0.5])\nfx.Record, fx.read_record, fx.InputError")
    assert _loaded_after(code) == []


def test_public_names_resolve_and_unknown_ones_are_refused() -> None:
    assert set(flexsym.__all__) == set(flexsym._LAZY) | {"InputError", "SolverError", "__version__"}
    for name in flexsym.__all__:
        assert getattr(flexsym, name) is not None, name
    assert set(flexsym.__all__) <= set(dir(flexsym))
    try:
        flexsym.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("an unknown attribute must raise AttributeError")
