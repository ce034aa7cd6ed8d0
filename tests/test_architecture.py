"""The package's house: layers that import only the layers below them, no import circle, short functions.

The layers, from the ground up (docs/architecture.md): core, model (the model's components), kernels (device code), stats (exact sums and
moments), observables, scene, engine, io, workflows, the public face (granwarp/__init__.py), cli. Every import is read from the source (lazy ones
inside functions too), so a shortcut that runs back up a floor fails here.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["core", "model", "kernels", "stats", "observables", "scene", "engine", "io", "workflows", "granwarp", "cli"]
LONGEST_FUNCTION = 120


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / "granwarp").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    for path in sorted((ROOT / "cli").glob("*.py")):
        out["granwarp.cli." + path.stem if path.stem != "__init__" else "granwarp.cli"] = path
    return out


def layer(mod: str) -> int:
    parts = mod.split(".")
    name = parts[1] if len(parts) > 1 else "granwarp"
    return LAYERS.index(name)


def imports(mod: str, path: Path, known: dict) -> set[str]:
    is_pkg = path.name == "__init__.py"
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                stem = base[: len(base) - node.level + 1]
                target = ".".join(stem + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [f"{target}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            target, names = "", [a.name for a in node.names]
        else:
            continue
        for t in [*names, target]:
            if t in known and t != mod:
                found.add(t)
                break
    return found


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: imports(m, p, known) for m, p in known.items()}


def test_no_import_runs_up_a_floor():
    g = graph()
    up = [(a, b) for a, targets in g.items() for b in targets if layer(b) > layer(a)]
    assert not up, "imports that run back up: " + ", ".join(f"{a} -> {b}" for a, b in up)


def test_no_import_circle():
    g = graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(g[m]):
            if state.get(t) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack[stack.index(t) :] + [t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


def test_kernels_import_no_host_layer_and_no_numpy():
    g = graph()
    for m, targets in g.items():
        if m.startswith("granwarp.kernels"):
            # the model's components give the kernels their device functions (their host twins stay in model/)
            assert all(t.split(".")[1] in ("core", "model", "kernels") for t in targets), (m, targets)
            tree = ast.parse(modules()[m].read_text())
            names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
            names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
            assert "numpy" not in names, f"{m} imports numpy: device code stays apart from the host"


def _own_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """A function's body, from its first statement, less the functions defined inside it (a kernel
    factory's @wp.func helpers are each measured by themselves); the signature, one option a line as
    the formatter writes a command's, is not counted."""
    lines = set(range(fn.body[0].lineno, fn.end_lineno + 1))
    for inner in ast.walk(fn):
        if inner is not fn and isinstance(inner, (ast.FunctionDef, ast.AsyncFunctionDef)):
            start = min([d.lineno for d in inner.decorator_list] + [inner.lineno])
            lines -= set(range(start, inner.end_lineno + 1))
    return len(lines)


def test_no_function_is_longer_than_a_screenful_or_two():
    long = []
    for mod, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _own_lines(node)
                if n > LONGEST_FUNCTION:
                    long.append(f"{mod}.{node.name} ({n} lines)")
    assert not long, "functions over 120 lines: " + ", ".join(long)


def test_the_test_sees_the_whole_package():
    # the checks above must read every module and resolve relative imports; a graph with no edges would pass
    g = graph()
    assert len(g) > 40
    assert "granwarp.kernels.row_solver" in g["granwarp.kernels.row_step"]
    assert "granwarp.observables" in g["granwarp.engine.batch"]
