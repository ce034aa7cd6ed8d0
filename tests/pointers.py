"""Pointers in docstrings and comments to a module, file, class, function or attribute that does not exist.

Run `python3 tests/pointers.py` from the repository root: it prints each stale pointer (file:line, the
name, why) and their count. It reads the comments and docstrings of granwarp/, cli/, tests/ and
benchmarks/ and checks
- file names (`name.py`, `engine/dataset.py`, `README.md`, ...) against the files of the repository, and
  that no path leads out of it (`../`);
- dotted names whose first part is a module of the package (`engine.batch.row_plans`, `stats.exact`,
  `granwarp.core.plan.Plan`), a module the package had once (`device`, `exact_kernels`, ...) or a class
  of the package (`Plan.observables`, `buffers.Outputs`), resolved as an import would resolve them (a
  package's name is its __init__'s or a submodule's), then the attribute through the class;
- names called with no arguments (`variables()`) and CamelCase names, against every name the tree defines
  or imports (backquoted lower-case names are often a file's attributes, `granwarp_file`: not checked).
Other dotted names (`np.float64`, `wp.func`, `st.F1`: a library's or a local variable's) are not checked.
"""

from __future__ import annotations

import ast
import builtins
import io
import re
import sys
import tokenize
from pathlib import Path

from granwarp.scene import _OWNER, _sections

ROOT = Path(__file__).resolve().parents[1]
TREES = ("granwarp", "cli", "tests", "benchmarks")
# modules the package had and has no more: a dotted name through one of them is stale
FORMER = {
    "device",
    "distributed",
    "exact_kernels",
    "forces",
    "kernels_block",
    "response_funcs",
    "row_observables",
    "strategy_parts",
    "thread_strategy",
    "block_strategy",
}
_SECTIONS = _sections()  # with the registered model components' keys ([rollover] reangle, ...)
SCENE_KEYS = {
    **{k: set(v or ()) for k, v in _SECTIONS.items()},
    "observables": _SECTIONS["observables"] | {k for k in _OWNER if "." not in k},
}
FILE_EXT = r"(?:py|md|toml|sh|cff|txt|json)"


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[0] == "cli":
        parts = ["granwarp", "cli", *parts[1:]]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


class Index:
    def __init__(self):
        self.files = sorted(p for t in TREES for p in (ROOT / t).rglob("*.py") if ".venv" not in p.parts)
        self.trees = {p: ast.parse(p.read_text(), str(p)) for p in self.files}
        self.modules = {module_name(p): p for p in self.files}
        self.top: dict[str, set[str]] = {}  # module -> names bound at its top level
        self.classes: dict[str, list[tuple[set[str], list[str]]]] = {}  # class -> [(members, bases)]
        self.names: set[str] = set(dir(builtins))  # every name defined, bound or imported anywhere
        self.repo_files = {
            str(p.relative_to(ROOT))
            for p in ROOT.rglob("*")
            if p.is_file() and ".venv" not in p.parts and ".git" not in p.parts
        }
        for p, tree in self.trees.items():
            mod = module_name(p)
            self.top[mod] = top = set()
            for node in ast.walk(tree):  # a factory's nested functions count as the module's
                if isinstance(node, ast.stmt):
                    top |= bound(node)
            for node in ast.walk(tree):
                if isinstance(node, ast.ClassDef):
                    members = set()
                    for item in node.body:
                        members |= bound(item)
                    for sub in ast.walk(node):  # self.x = ... in its methods
                        if (
                            isinstance(sub, ast.Attribute)
                            and isinstance(sub.ctx, ast.Store)
                            and isinstance(sub.value, ast.Name)
                            and sub.value.id == "self"
                        ):
                            members.add(sub.attr)
                    bases = [ast.unparse(b).split(".")[-1] for b in node.bases]
                    self.classes.setdefault(node.name, []).append((members, bases))
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    self.names.add(node.name)
                elif isinstance(node, ast.arg):
                    self.names.add(node.arg)
                elif isinstance(node, ast.Name):
                    self.names.add(node.id)
                elif isinstance(node, ast.Attribute):
                    self.names.add(node.attr)
                elif isinstance(node, ast.alias):
                    self.names.add((node.asname or node.name).split(".")[0])
                    self.names.update(node.name.split("."))
                elif isinstance(node, ast.keyword) and node.arg:
                    self.names.add(node.arg)
        self.short = {}  # a module's name from any of its last parts
        for mod in self.modules:
            parts = mod.split(".")
            for i in range(len(parts)):
                self.short.setdefault(".".join(parts[i:]), set()).add(mod)

    def class_has(self, cls: str, attr: str, seen=()) -> bool | None:
        """True/False; None where a base class is not the tree's (then its attributes are unknown)."""
        unknown = False
        for members, bases in self.classes.get(cls, []):
            if attr in members:
                return True
            for b in bases:
                if b in self.classes and b not in seen:
                    r = self.class_has(b, attr, (*seen, cls))
                    if r:
                        return True
                    unknown |= r is None
                elif b not in ("object", "NamedTuple", "Protocol"):
                    unknown = True
        return None if unknown else False

    def resolve(self, dotted: str) -> str | None:
        """Why `dotted` names nothing (None: it resolves, or is not a name of this package)."""
        parts = dotted.split(".")
        if parts[0] == "granwarp":
            parts = parts[1:]
            if not parts:
                return None
        head = parts[0]
        if len(parts) == 2 and parts[1] in (SCENE_KEYS.get(head) or ()):
            return None  # a scene key: `observables.depths`, `response.forces`
        if head in FORMER:
            return f"no module {head}"
        # the longest leading run of parts that names a module
        for k in range(len(parts), 0, -1):
            mods = self.short.get(".".join(parts[:k]))
            if mods:
                break
        else:
            if head in self.classes and len(parts) > 1:
                r = self.class_has(head, parts[1])
                return None if r is not False else f"class {head} has no {parts[1]}"
            return None
        rest = parts[k:]
        if not rest:
            return None
        errors = []
        for mod in sorted(mods):
            name = rest[0]
            if name in self.top[mod] or f"{mod}.{name}" in self.modules:
                if len(rest) > 1 and name in self.classes and f"{mod}.{name}" not in self.modules:
                    r = self.class_has(name, rest[1])
                    if r is False:
                        errors.append(f"class {name} has no {rest[1]}")
                        continue
                return None
            # `scene.runs`, `plan.observables`: an attribute of the module's class of that name
            cls = next((c for c in self.classes if c.lower() == mod.split(".")[-1].replace("_", "")), None)
            if cls and self.class_has(cls, name) is not False:
                return None
            errors.append(f"module {mod} has no {name}")
        return errors[0]


def bound(node) -> set[str]:
    """Names a statement binds at the level it is written at."""
    out = set()
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        out.add(node.name)
    elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name):
                    out.add(n.id)
    elif isinstance(node, (ast.Import, ast.ImportFrom)):
        for a in node.names:
            out.add((a.asname or a.name).split(".")[0])
    elif isinstance(node, (ast.If, ast.Try, ast.With, ast.For)):
        for sub in ast.iter_child_nodes(node):
            if isinstance(sub, ast.stmt):
                out |= bound(sub)
        for h in getattr(node, "handlers", []):
            for sub in h.body:
                out |= bound(sub)
    return out


def texts(path: Path, tree) -> list[tuple[int, str]]:
    """(line, text) of each comment and docstring of a file."""
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type == tokenize.COMMENT:
            out.append((tok.start[0], tok.string))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                start = body[0].lineno
                for i, line in enumerate(body[0].value.value.splitlines()):
                    out.append((start + i, line))
    return out


FILE_RE = re.compile(rf"(?<![\w/.-])((?:\.\./|\.?/)?[\w-]+(?:/[\w.-]+)*\.{FILE_EXT})\b")
DOTTED_RE = re.compile(r"(?<![\w./-])([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?![\w/-]|\.[A-Za-z_(\[])")
OUTSIDE_RE = re.compile(r"(?<![\w.])(\.\./[\w./<>-]+)")
CALL_RE = re.compile(r"(?<![\w.])([A-Za-z_]\w*)\(\)")
CAMEL_RE = re.compile(r"(?<![\w.])([A-Z][a-z0-9]+(?:[A-Z][a-z0-9]*)+)(?![\w])")


def check_file_name(ix: Index, path: Path, name: str) -> str | None:
    if name.startswith("/path/to/"):
        return None  # a placeholder
    if name.startswith("../"):
        return "a path outside the repository"
    name = name.removeprefix("./")
    base = path.parent.relative_to(ROOT)
    candidates = {name, str(base / name), f"granwarp/{name}", f"granwarp/observables/{name}"}
    if any(c in ix.repo_files for c in candidates):
        return None
    if any(f == name or f.endswith("/" + name) for f in ix.repo_files):
        return None
    if Path(name).name in {"pyproject.toml", "setup.py"}:
        return None
    return "no such file"


def stale(ix: Index):
    for path in ix.files:
        rel = path.relative_to(ROOT)
        if rel == Path("tests/pointers.py"):
            continue
        for line, text in texts(path, ix.trees[path]):
            spans = []
            for m in OUTSIDE_RE.finditer(text):
                spans.append(m.span())
                yield rel, line, m.group(1), "a path outside the repository"
            for m in FILE_RE.finditer(text):
                if any(a <= m.start() < b for a, b in spans):
                    continue
                spans.append(m.span())
                why = check_file_name(ix, path, m.group(1))
                if why:
                    yield rel, line, m.group(1), why
            for m in DOTTED_RE.finditer(text):
                if any(a <= m.start() < b for a, b in spans):
                    continue
                why = ix.resolve(m.group(1))
                if why:
                    yield rel, line, m.group(1), why
            for regex in (CALL_RE, CAMEL_RE):
                for m in regex.finditer(text):
                    name = m.group(1)
                    if name not in ix.names and name not in KNOWN_WORDS:
                        yield rel, line, name, "defined nowhere in the tree"


# CamelCase and backquoted words that are not Python names of the tree: products, formats, libraries' names
KNOWN_WORDS = {
    "NumPy",
    "ParaView",
    "PyPI",
    "GitHub",
    "HDF5",
    "CuPy",
    "JAX",
    "PyTorch",
    "Numba",
    "NetCDF",
    "DataTree",
    "DataArray",
    "RecordingStream",
    "TimeColumn",
    "Scalars",
    "OpenMP",
    "JSON",
    "TOML",
    "LaTeX",
    "MathJax",
    "PyTest",
    "NaN",
    "MiB",
    "GiB",
    "KiB",
    "MemAvailable",
    "WebGL",
    "WebGPU",
    "SwiftShader",
    "TwoProduct",
    "Line2D",
}


def main() -> int:
    ix = Index()
    found = sorted(set(stale(ix)))
    for rel, line, name, why in found:
        print(f"{rel}:{line}: {name}: {why}")
    print(f"{len(found)} stale pointers")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
