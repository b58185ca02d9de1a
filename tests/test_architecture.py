"""The package's layers, read from its imports: no module imports a layer above its own, the numeric
core imports nothing else of dualspin, and there is no import cycle (function-level imports included)."""

from __future__ import annotations

import ast
from pathlib import Path

import dualspin

ROOT = Path(dualspin.__file__).parent

# bottom to top; a module may import its own layer and the ones below (README, "Architecture")
LAYERS = {
    "core": ["core"],
    "models": ["errors", "vehicle", "compensators", "plant", "margins", "hardware"],
    "io": ["units", "display", "config", "csvformat", "output"],
    "params": ["params"],
    "results": ["results"],
    "studies": ["analysis", "sampled", "frequency", "sweep", "montecarlo", "simulate", "design", "paper",
                "review", "parallel", "distributed", "scenario", "tdmc"],
    "ui": ["cli", "textout", "report", "plots", "progress", "warm", "__init__"],
}
RANK = {name: i for i, (layer, mods) in enumerate(LAYERS.items()) for name in mods}

# The one exception: the result objects' notebook views (``Analysis.plot``, ``_repr_html_``, python-control
# style) draw through ``plots`` and word the verdicts through ``textout``, imported inside those functions
# only; a module-level import of these is still a violation (test_notebook_views_import_the_ui_at_call_time).
NOTEBOOK_VIEWS = {("analysis", "plots"), ("analysis", "textout")}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    return ".".join(rel.parts)


def _top(name: str) -> str:
    """The layer key of a dualspin module name (``core.solve`` -> ``core``)."""
    return name.split(".")[0]


def _imports(path: Path, source: str | None = None) -> set[str]:
    """Every dualspin module ``path`` imports, anywhere in the file, as names relative to the package."""
    pkg = _module_name(path).split(".")[:-1]
    out = set()
    source = path.read_text(encoding="utf-8") if source is None else source
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - (node.level - 1)] if node.level > 1 else pkg
                target = base + (node.module.split(".") if node.module else [])
                if node.module:
                    out.add(".".join(target))
                for a in node.names:         # `from . import sweep`, `from .core import solve`
                    cand = ".".join(target + [a.name])
                    if (ROOT / Path(*target, a.name)).with_suffix(".py").exists() or (ROOT / Path(*target, a.name)).is_dir():
                        out.add(cand)
            elif node.module and node.module.startswith("dualspin"):
                out.add(node.module[len("dualspin."):] if node.module != "dualspin" else "__init__")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("dualspin."):
                    out.add(a.name[len("dualspin."):])
    return {x for x in out if x}


def _graph() -> dict[str, set[str]]:
    g = {}
    for path in ROOT.rglob("*.py"):
        mod = _module_name(path)
        if mod.endswith("__init__") and mod != "__init__":
            mod = mod[: -len(".__init__")]
        g[mod] = {m for m in _imports(path) if m != mod and (mod, m) not in NOTEBOOK_VIEWS}
    return g


def test_notebook_views_import_the_ui_at_call_time():
    """The NOTEBOOK_VIEWS edges exist only inside functions: never at a module's top level."""
    for mod, ui in NOTEBOOK_VIEWS:
        path = ROOT / f"{mod}.py"
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = ast.Module(body=[n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom, ast.If, ast.Try))],
                         type_ignores=[])
        assert ui not in _imports(path, ast.unparse(top)), f"{mod} imports {ui} at module level"


def test_every_module_has_a_layer():
    for mod in _graph():
        assert _top(mod) in RANK, f"{mod} is not assigned to a layer in LAYERS (and the README)"


def test_no_module_imports_a_layer_above_its_own():
    bad = []
    for mod, deps in _graph().items():
        for d in deps:
            if RANK[_top(d)] > RANK[_top(mod)]:
                bad.append(f"{mod} ({_layer(mod)}) imports {d} ({_layer(d)})")
    assert not bad, "\n".join(bad)


def _layer(mod: str) -> str:
    return next(k for k, v in LAYERS.items() if _top(mod) in v)


def test_the_core_imports_nothing_else_of_dualspin():
    for mod, deps in _graph().items():
        if _top(mod) == "core":
            assert all(_top(d) == "core" for d in deps), f"{mod} imports {sorted(deps)}"


def test_no_import_cycle():
    g = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(g.get(m, ())):
            if d not in g:
                continue
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_violation():
    """The layer test can fail: a core module importing the results table (inside a function, too)."""
    path = ROOT / "core" / "closedform.py"
    src = path.read_text(encoding="utf-8") + "\ndef f():\n    from ..results import row\n    from .. import sweep\n"
    assert {"results", "sweep"} <= _imports(path, src)
    assert RANK[_top("results")] > RANK[_top("core.closedform")]


def test_no_configuration_key_strings_below_params():
    """Dotted configuration keys live in params (and above): the core never spells one."""
    for path in (ROOT / "core").rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for key in ("vehicle.", "controller.", "passive.", "damper."):
            for line in text.splitlines():
                code = line.split("#")[0]
                if f'"{key}' in code or f"'{key}" in code:
                    raise AssertionError(f"{path.name}: configuration key in the core: {line.strip()}")
