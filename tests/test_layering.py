"""The package's import structure, read with ``ast``: layers, no cycles, no private names across modules, lazy imports explained.

Every ``.py`` file of the package is parsed: ``tinav/**``, ``kernels/**`` (as ``tinav.kernels.*``) and ``envs/**``
(as ``tinav.envs.*``). Imports inside functions count as much as those at the top.

How an import statement becomes edges of the module graph:
- ``import tinav.a.b`` and ``from tinav.a.b import name`` import ``tinav.a.b``; ``from tinav.a import b`` imports the
  submodule ``tinav.a.b`` when there is one. Relative imports are resolved against the importer's package; a literal
  ``importlib.import_module("tinav.x")`` counts as an import too.
- ``from tinav.a import Name`` (a name, not a submodule) imports the package ``tinav.a``, whose ``__init__`` runs, except
  from inside ``tinav.a`` itself: a submodule reading a name its own package re-exports depends on the submodule that
  defines it, so the edge goes there (through the ``__init__``'s ``from ... import`` lines). Otherwise every package
  whose ``__init__`` gathers its submodules would look like a cycle with each of them.
- Importing ``tinav.a.b`` from outside ``tinav.a`` also runs ``tinav/a/__init__.py`` first: an implicit edge to
  ``tinav.a``. It takes part in the cycle check, and the layer check looks through it at what that ``__init__``
  imports (``tinav.viz`` sits in the top layer but holds the colours that the envs draw with: fine while its
  ``__init__`` imports nothing above the envs).

Each violation prints on one line, ``module -> imported (line N): reason``, so that a failure reads as a to-do list.
"""

from __future__ import annotations

import ast
import functools
import re
from collections import defaultdict, deque
from dataclasses import dataclass
from pathlib import Path

# The architecture, lowest layer first: a module may import its own layer and the layers below. The longest matching
# prefix places a module ("tinav.viz.colors" sits below "tinav.viz"); "tinav" itself matches the package __init__ only.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    # tinav.__main__ (the `tinav` console script) runs the tools by name, as the aliases do: it sits in its package's layer.
    ("base", ("tinav", "tinav.__main__", "tinav.actions", "tinav.cli", "tinav.errors", "tinav.io", "tinav.runtime", "tinav.timing")),
    ("kernels", ("tinav.kernels",)),
    ("scene", ("tinav.scene",)),
    # Pictures that depend on nothing above the scene: the envs draw their map with them, training its curve.
    (
        "render/sim/nav",
        ("tinav.render", "tinav.sim", "tinav.nav", "tinav.metrics", "tinav.viz.colors", "tinav.viz.topdown", "tinav.viz.plots"),
    ),
    ("data", ("tinav.data",)),
    ("envs", ("tinav.envs",)),
    ("agent", ("tinav.agent",)),
    ("train/eval", ("tinav.train", "tinav.training", "tinav.eval", "tinav.distributed")),
    (
        "viz/demo/report",
        (
            "tinav.viz",
            "tinav.demo",
            "tinav.report",
            # thin CLI aliases kept for their `python -m` names
            # adapters to the RL libraries (optional extras): over the envs and the agents
            "tinav.integrations",
            "tinav.bench",
            "tinav.results",
            "tinav.analysis",
            "tinav.views",
            "tinav.agent.explain",
        ),
    ),
]
EXACT_ONLY = {"tinav"}  # prefixes that place that module only, not its submodules

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = {"tinav": ROOT / "tinav", "tinav.kernels": ROOT / "kernels", "tinav.envs": ROOT / "envs"}
LAZY_COMMENT = re.compile(r"#\s*lazy:\s*\S")


# ---------------------------------------------------------------------------------------------
# The checker: pure functions over {module name: source}
# ---------------------------------------------------------------------------------------------
def layer_of(module: str) -> int | None:
    """Index in LAYERS of the longest prefix matching ``module``; None when none does."""
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            matches = module == p or (p not in EXACT_ONLY and module.startswith(p + "."))
            if matches and len(p) > best_len:
                best, best_len = i, len(p)
    return best


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def inside(module: str, package: str) -> bool:
    return module.startswith(package + ".")


@dataclass(frozen=True)
class Edge:
    importer: str
    target: str  # the module this statement makes the importer depend on
    line: int
    lazy: bool  # inside a function body
    source: str = ""  # for `from X import name`: X (resolved)
    name: str = ""  # for `from X import name`: name, when it is not a submodule
    via: str = ""  # implicit edges: the submodule whose import runs this package's __init__

    def __str__(self) -> str:
        return f"{self.importer} -> {self.target} (line {self.line})"


@dataclass(frozen=True)
class Violation:
    edge: Edge | None
    reason: str
    module: str = ""  # for violations of a module, not of an import

    def __str__(self) -> str:
        if self.edge is None:
            return f"{self.module}: {self.reason}"
        return f"{self.edge}: {self.reason}"


class _ImportFinder(ast.NodeVisitor):
    """Import statements, and literal importlib.import_module calls, each with whether it sits in a function body."""

    def __init__(self) -> None:
        self.depth = 0
        self.found: list[tuple[ast.AST, bool]] = []

    def _scope(self, node: ast.AST) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _scope

    def visit_Import(self, node: ast.Import) -> None:
        self.found.append((node, self.depth > 0))

    visit_ImportFrom = visit_Import

    def visit_Call(self, node: ast.Call) -> None:
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        if name == "import_module" and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            self.found.append((node, self.depth > 0))
        self.generic_visit(node)


@functools.cache  # walking the syntax trees is the slow part; sources repeat across the tests
def _imports_in(source: str) -> list[tuple[ast.AST, bool]]:
    finder = _ImportFinder()
    finder.visit(ast.parse(source))
    return finder.found


class Graph:
    """The import edges of a set of modules.

    Args:
        sources: ``{module name: source text}``; a name is a package when others lie under it, or when listed in
            ``packages``.
        packages: names that are package ``__init__`` modules (needed only for a package without submodules).
    """

    def __init__(self, sources: dict[str, str], packages: set[str] | None = None):
        self.sources = sources
        self.modules = set(sources)
        self.packages = set(packages or ()) | {m.rsplit(".", 1)[0] for m in sources if "." in m}
        self.found = {m: _imports_in(src) for m, src in sources.items()}
        self.exports = {p: self._exports(p) for p in self.packages if p in self.found}
        self.edges = [e for m in sorted(self.modules) for e in self._edges(m)]
        self.edges += self._implicit(self.edges)

    def _base(self, importer: str, node: ast.ImportFrom) -> str:
        if not node.level:
            return node.module or ""
        package = importer if importer in self.packages else importer.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        return f"{package}.{node.module}" if node.module else package

    def _exports(self, package: str) -> dict[str, tuple[str, str]]:
        """``{alias: (module, name)}`` of the ``from module import name`` lines at the top of a package's ``__init__``."""
        out = {}
        for node, lazy in self.found[package]:
            if isinstance(node, ast.ImportFrom) and not lazy:
                base = self._base(package, node)
                for a in node.names:
                    out[a.asname or a.name] = (base, a.name)
        return out

    def defining_module(self, package: str, name: str, depth: int = 0) -> str:
        """The module that defines ``name`` as ``package`` re-exports it (the package itself if it defines it)."""
        if package not in self.exports or name not in self.exports[package] or depth > 10:
            return package
        module, original = self.exports[package][name]
        if f"{module}.{original}" in self.modules:
            return f"{module}.{original}"
        if module in self.exports and module != package:
            return self.defining_module(module, original, depth + 1)
        return module

    def _edges(self, importer: str) -> list[Edge]:
        out = []
        for node, lazy in self.found[importer]:
            line = node.lineno
            if isinstance(node, ast.Import):
                out += [Edge(importer, a.name, line, lazy) for a in node.names if _is_tinav(a.name)]
            elif isinstance(node, ast.Call):
                if _is_tinav(node.args[0].value):
                    out.append(Edge(importer, node.args[0].value, line, lazy))
            else:
                base = self._base(importer, node)
                if not _is_tinav(base):
                    continue
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    if sub in self.modules:
                        out.append(Edge(importer, sub, line, lazy, source=base))
                        continue
                    name = "" if a.name == "*" else a.name
                    target = self.defining_module(base, a.name) if inside(importer, base) else base
                    out.append(Edge(importer, target, line, lazy, source=base, name=name))
        return out

    def _implicit(self, edges: list[Edge]) -> list[Edge]:
        """Importing tinav.a.b from outside tinav.a runs tinav/a/__init__.py first."""
        out = {}
        for e in edges:
            parts = e.target.split(".")
            for i in range(2, len(parts)):
                package = ".".join(parts[:i])
                if package in self.modules and e.importer != package and not inside(e.importer, package):
                    out.setdefault((e.importer, package), Edge(e.importer, package, e.line, e.lazy, via=e.target))
        return list(out.values())

    def explicit(self) -> list[Edge]:
        return [e for e in self.edges if not e.via]


def _is_tinav(module: str) -> bool:
    return module == "tinav" or module.startswith("tinav.")


def layer_violations(g: Graph) -> list[Violation]:
    """Modules no layer places, imports of modules that do not exist, and imports of a higher layer."""
    out = [Violation(None, "unmapped module: no prefix in LAYERS places it", module=m) for m in sorted(g.modules) if layer_of(m) is None]
    names = [n for n, _ in LAYERS]
    for e in g.explicit():
        if e.target not in g.modules:
            out.append(Violation(e, "no such module in the tree"))
            continue
        li, lt = layer_of(e.importer), layer_of(e.target)
        if li is not None and lt is not None and lt > li:
            out.append(Violation(e, f"layer {names[li]} imports layer {names[lt]}"))
    top = {m: [e for e in g.explicit() if e.importer == m and not e.lazy] for m in g.packages}
    for e in g.edges:
        if not e.via or layer_of(e.importer) is None or (layer_of(e.via) or 0) > layer_of(e.importer):
            continue  # an explicit import of a higher layer is reported once, above
        for inner in top.get(e.target, []):
            lt = layer_of(inner.target)
            if inner.target in g.modules and lt is not None and lt > layer_of(e.importer):
                what = f"{inner.target} (layer {names[lt]}, line {inner.line})"
                reason = f"importing {e.via} runs {e.target}'s __init__, which imports {what}"
                out.append(Violation(e, reason))
    return out


def import_cycles(g: Graph) -> list[list[Edge]]:
    """One cycle (a list of edges) per strongly connected group of modules, shortest through its first module."""
    succ: dict[str, dict[str, Edge]] = defaultdict(dict)
    for e in g.edges:
        if e.importer != e.target and e.target in g.modules:
            succ[e.importer].setdefault(e.target, e)
    cycles = []
    for group in _strongly_connected(g.modules, succ):
        if len(group) < 2:
            continue
        start = min(group)
        prev: dict[str, Edge] = {}
        queue = deque([start])
        while queue and start not in prev:
            m = queue.popleft()
            for t, e in sorted(succ[m].items()):
                if t in group and t not in prev:
                    prev[t] = e
                    queue.append(t)
        path, node = [], start
        while True:
            e = prev[node]
            path.append(e)
            node = e.importer
            if node == start:
                break
        cycles.append(path[::-1])
    return cycles


def _strongly_connected(nodes: set[str], succ: dict[str, dict[str, Edge]]) -> list[set[str]]:
    """Tarjan's algorithm, iterative."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups = []
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(sorted(succ[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(succ[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = set()
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    group.add(m)
                    if m == node:
                        break
                groups.append(group)
    return groups


def format_cycle(cycle: list[Edge]) -> str:
    steps = " -> ".join(f"{e.target} (line {e.line}{', lazy' if e.lazy else ''}{', runs its __init__' if e.via else ''})" for e in cycle)
    return f"cycle: {cycle[0].importer} -> {steps}"


def private_violations(g: Graph) -> list[Violation]:
    """``from tinav.a import _b`` from another module, and a private module ``tinav.a._b`` imported from outside ``tinav.a``."""
    out = {}
    for e in g.explicit():
        if e.name and is_private(e.name) and e.importer != e.source:
            out[(e, "name")] = Violation(e, f"imports the private name {e.name} of {e.source}")
        parts = e.target.split(".")
        for i, part in enumerate(parts):
            owner = ".".join(parts[:i])
            if is_private(part) and e.importer != owner and not inside(e.importer, owner):
                out[(e, "module")] = Violation(e, f"imports the private module {'.'.join(parts[: i + 1])} from outside {owner}")
                break
    return list(out.values())


def unexplained_lazy_imports(g: Graph) -> list[Violation]:
    """Imports of tinav modules inside functions whose first line lacks a ``# lazy: <reason>`` comment."""
    out = {}
    for e in g.explicit():
        if e.lazy and (e.importer, e.line) not in out:
            line = g.sources[e.importer].splitlines()[e.line - 1]
            if not LAZY_COMMENT.search(line):
                out[(e.importer, e.line)] = Violation(e, "import inside a function without a `# lazy: <reason>` comment")
    return list(out.values())


# ---------------------------------------------------------------------------------------------
# The real tree
# ---------------------------------------------------------------------------------------------
def load_tree() -> tuple[dict[str, str], set[str]]:
    """``{module name: source}`` of every .py file of the package, and the names of its packages."""
    sources, packages = {}, set()
    for prefix, folder in PACKAGE_DIRS.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("").parts
            if "__pycache__" in rel:
                continue
            if rel[-1] == "__init__":
                rel = rel[:-1]
            name = ".".join((prefix, *rel))
            if path.name == "__init__.py":
                packages.add(name)
            sources[name] = path.read_text()
    return sources, packages


@functools.cache
def real_graph() -> Graph:
    return Graph(*load_tree())


def report(title: str, violations: list) -> str:
    lines = sorted(map(str, violations))
    return f"{len(lines)} {title}:\n" + "\n".join(lines)


def test_the_tree_is_read():
    g = real_graph()
    assert {"tinav", "tinav.sim", "tinav.kernels.collision", "tinav.envs.core", "tinav.scene.scene"} <= g.modules
    assert len(g.modules) >= 40 and len(g.explicit()) >= 100  # every file, every import


def test_the_tree_respects_the_layers():
    v = layer_violations(real_graph())
    assert not v, report("layer violations (module -> imported (line N): reason)", v)


def test_no_import_cycles():
    cycles = import_cycles(real_graph())
    assert not cycles, f"{len(cycles)} import cycles:\n" + "\n".join(map(format_cycle, cycles))


def test_no_private_names_across_modules():
    v = private_violations(real_graph())
    assert not v, report("imports of private names across modules", v)


def test_imports_inside_functions_say_why():
    v = unexplained_lazy_imports(real_graph())
    assert not v, report("imports inside functions without a reason", v)


# ---------------------------------------------------------------------------------------------
# The checker catches what it is for
# ---------------------------------------------------------------------------------------------
def inject(sources: dict[str, str], module: str, code: str) -> tuple[dict[str, str], int]:
    """``sources`` with ``code`` appended to ``module``; returns them and the line number of the code's import."""
    text = sources[module].rstrip("\n") + "\n\n\n"
    line = text.count("\n") + 1 + next(i for i, s in enumerate(code.splitlines()) if "import" in s)
    return {**sources, module: text + code}, line


def test_the_checker_catches_the_old_cycles():
    sources, packages = load_tree()
    # data <-> envs: the stats replaying ground-truth actions through the env.
    sources, data_line = inject(
        sources, "tinav.data.stats", "def _replay():\n    from tinav.envs.vlnce import VLNCEEnv\n    return VLNCEEnv\n"
    )
    # agent <-> train: an agent module reaching into the trainer for its private text features.
    sources, agent_line = inject(
        sources, "tinav.agent.actors", "def _features():\n    from tinav.train import _text_features\n    return _text_features\n"
    )
    g = Graph(sources, packages)

    layers = {(v.edge.importer, v.edge.target, v.edge.line) for v in layer_violations(g) if v.edge}
    assert ("tinav.data.stats", "tinav.envs.vlnce", data_line) in layers
    assert ("tinav.agent.actors", "tinav.train", agent_line) in layers
    private = [v for v in private_violations(g) if v.edge.importer == "tinav.agent.actors" and v.edge.line == agent_line]
    assert [v.edge.name for v in private] == ["_text_features"]
    lazy = {(v.edge.importer, v.edge.line) for v in unexplained_lazy_imports(g)}
    assert {("tinav.data.stats", data_line), ("tinav.agent.actors", agent_line)} <= lazy

    pair = {
        "tinav": "",
        "tinav.sim": "from tinav.metrics import spl\n",
        "tinav.metrics": "def f():\n    from tinav.sim import Sim  # lazy: x\n",
    }
    cycles = import_cycles(Graph(pair))
    assert len(cycles) == 1
    assert {e.importer for e in cycles[0]} == {"tinav.sim", "tinav.metrics"}
    assert format_cycle(cycles[0]) == "cycle: tinav.metrics -> tinav.sim (line 2, lazy) -> tinav.metrics (line 1)"


def test_the_checker_reads_packages_as_documented():
    base = {
        "tinav": "",
        "tinav.scene": "from tinav.scene.scene import Box\nfrom .generate import generate_scene\n",
        "tinav.scene.scene": "X = 1\n",
        "tinav.scene.generate": "from tinav.scene import Box\nfrom . import scene\nfrom ._util import helper\n",
        "tinav.scene._util": "def helper(): ...\n",
        "tinav.viz": "",
        "tinav.viz.colors": "",
        "tinav.viz.panels": "import tinav.envs.core\n",
        "tinav.envs": "",
        "tinav.envs.core": "from tinav.viz.colors import PALETTE\nfrom tinav.scene._util import helper\n",
    }
    g = Graph(base)
    edges = {(e.importer, e.target, e.line) for e in g.explicit()}
    # A self-package re-export resolves to its defining submodule; relative imports resolve; a package's
    # __init__ gathering its submodules is no cycle.
    assert ("tinav.scene.generate", "tinav.scene.scene", 1) in edges
    assert ("tinav.scene.generate", "tinav.scene.scene", 2) in edges
    assert ("tinav.scene", "tinav.scene.generate", 2) in edges
    assert import_cycles(g) == []
    assert layer_violations(g) == []
    # A private module is private to its package.
    assert [str(v) for v in private_violations(g)] == [
        "tinav.envs.core -> tinav.scene._util (line 2): imports the private module tinav.scene._util from outside tinav.scene"
    ]
    # tinav.viz's __init__ runs when the envs import its colours: it must not pull the panels in.
    bad = Graph({**base, "tinav.viz": "from tinav.viz import panels\n"})
    assert any("runs tinav.viz's __init__, which imports tinav.viz.panels" in str(v) for v in layer_violations(bad))
    assert [{e.importer for e in c} for c in import_cycles(bad)] == [{"tinav.envs.core", "tinav.viz", "tinav.viz.panels"}]
    # Unplaced modules and imports of missing ones are reported; a `# lazy:` comment needs a reason.
    odd = Graph({"tinav": "", "tinav.readme": "", "tinav.sim": "def f():\n    import tinav.gone  # lazy:\n"})
    assert sorted(map(str, layer_violations(odd))) == [
        "tinav.readme: unmapped module: no prefix in LAYERS places it",
        "tinav.sim -> tinav.gone (line 2): no such module in the tree",
    ]
    assert len(unexplained_lazy_imports(odd)) == 1


# ---------------------------------------------------------------------------------------------
# Model families: only tinav.agent.registry knows which model is which
# ---------------------------------------------------------------------------------------------
MODEL_NAMES = {"cma", "law", "cma+erg", "law+erg", "sasra", "bg-cma", "graph-cma", "waypoint-models"}
FAMILY_ATTRIBUTES = {"erg", "nodes", "with_erg", "encode", "detector"}  # what hasattr() once probed to find a family


def family_tests(sources: dict[str, str]) -> list[str]:
    """Comparisons against model names (``m == "bg-cma"``, ``m in ("bg-cma", ...)``) and ``hasattr`` probes of a family."""
    found = []
    for module, src in sources.items():
        if module == "tinav.agent.registry":
            continue
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.Compare):
                consts = []
                for c in [node.left, *node.comparators]:
                    elts = c.elts if isinstance(c, ast.Tuple | ast.List | ast.Set) else [c]
                    consts += [e.value for e in elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
                if MODEL_NAMES & set(consts):
                    found.append(f"{module} (line {node.lineno}): compares with the model name(s) {sorted(MODEL_NAMES & set(consts))}")
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("hasattr", "getattr"):
                if len(node.args) >= 2 and isinstance(node.args[1], ast.Constant) and node.args[1].value in FAMILY_ATTRIBUTES:
                    found.append(f"{module} (line {node.lineno}): {node.func.id}(..., {node.args[1].value!r}) probes a model family")
    return found


def test_only_the_registry_knows_model_families():
    sources, _ = load_tree()
    found = family_tests(sources)
    assert not found, "ask tinav.agent.registry (agent.spec) instead:\n" + "\n".join(found)


def test_the_family_check_catches_the_old_probes():
    sources, _ = load_tree()
    bad = dict(sources)
    bad["tinav.eval"] += '\n\ndef _old(tcfg, actor):\n    return tcfg.model in ("bg-cma", "graph-cma") or hasattr(actor.agent, "erg")\n'
    found = family_tests(bad)
    assert any("compares with the model name(s) ['bg-cma', 'graph-cma']" in f for f in found), found
    assert any("hasattr(..., 'erg')" in f for f in found), found
