"""Wrong-physics mutations and the test files that catch them (docs/testing.md, "Mutations").

Each mutation is one small textual patch of one source file of the package, a rule of the specification broken
on purpose. `run` applies each, one at a time, to a temporary copy of the repository (never to the
working tree), runs each physics test file alone against that copy (`pytest -x`, the copy first on
sys.path) and records whether the file fails (it catches the mutation) or passes. The run is
resumable: every (mutation, file) outcome is a JSON file under the output folder, and an outcome
already there is not run again. `collect` gathers them into tests/data/mutations.json, `table` writes
the table of docs/testing.md from that record, and tests/test_mutations.py checks that every patch
still applies to today's source and that the page's table is the record's.

    python benchmarks/mutations.py check                      # every patch applies (no run)
    nohup nice python benchmarks/mutations.py run --out /work/runs/mutations > log 2>&1 &
    python benchmarks/mutations.py collect --out /work/runs/mutations
    python benchmarks/mutations.py table                      # rewrite docs/testing.md's table
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "data" / "mutations.json"
PAGE = ROOT / "docs" / "testing.md"
BEGIN, END = "<!-- mutation table: begin -->", "<!-- mutation table: end -->"

# the test files that check physics (the matrix's columns); the others test the product around it
PHYSICS_FILES = (
    "test_physics.py",
    "test_physics_rules.py",
    "test_observables.py",
    "test_ensemble.py",
    "test_fabric.py",
    "test_field.py",
    "test_exact_sums.py",
    "test_pf_exact.py",
    "test_paper_claims.py",
    "test_paper_claims_balance.py",
    "test_response.py",
    "test_response_reference.py",
    "test_comparison.py",
    "test_block_strategy.py",
    "test_hard_cases.py",
)


@dataclass(frozen=True)
class Mutation:
    name: str
    rule: str  # the rule it breaks, in a few words
    path: str  # the source file, relative to the repository
    old: str | tuple[str, ...]  # one pattern or several, each found exactly once in the file
    new: str | tuple[str, ...]  # what each pattern becomes
    # a test file is run against it only if its text matches this (the observable the mutation breaks
    # must be turned on there); None: every physics file
    needs: str | None = None


MUTATIONS = (
    Mutation(
        "capacities-swapped",
        "the two bonds' rollover capacities exchanged",
        "granwarp/kernels/row_setup.py",
        (
            "hi = capacity(V, c2, s2)\n                lo = capacity(V, c1, s1)",
            "hi = capacity(V, wp.cos(x2), wp.sin(x2))\n                lo = capacity(V, wp.cos(x1), wp.sin(x1))",
        ),
        (
            "hi = capacity(V, c1, s1)\n                lo = capacity(V, c2, s2)",
            "hi = capacity(V, wp.cos(x1), wp.sin(x1))\n                lo = capacity(V, wp.cos(x2), wp.sin(x2))",
        ),
    ),
    Mutation(
        "capacity-tan",
        "a bond's capacity V tan(theta) instead of V cot(theta)",
        "granwarp/model/rollover.py",
        "return V * c / s",
        "return V * s / c",
    ),
    Mutation(
        "buttress-weightless",
        "a buttress site added without its own weight",
        "granwarp/kernels/row_setup.py",
        "st.V[p, cur + sb] = W",
        "st.V[p, cur + sb] = zero",
    ),
    Mutation(
        "tolerance-looser",
        "the fixpoint tolerance a million times looser",
        "granwarp/engine/batch.py",
        "T(params.tolerance)",
        "T(params.tolerance * 1e6)",
    ),
    Mutation(
        "chain-threshold-doubled",
        "a chain bond above 2c x its row's mean",
        "granwarp/observables/chains.py",
        "threshold = out.chains.factor * c.row.total_f",
        "threshold = T(2.0) * out.chains.factor * c.row.total_f",
        needs=r"chain",
    ),
    Mutation(
        "pf-bin-shifted",
        "P(f) reported one bin to the right",
        "granwarp/observables/force_distribution.py",
        "return P / norm, np.sqrt(np.maximum(P, 0)) / norm",
        "P = np.roll(P, 1, axis=1)\n        return P / norm, np.sqrt(np.maximum(P, 0)) / norm",
        needs=r"force_distribution|pf_|pile-400",
    ),
    Mutation(
        "push-sign",
        "the bonds carry Gx + R - L instead of Gx - R + L",
        "granwarp/kernels/row_setup.py",
        "st.Ax, st.R, st.L) - Rs + Ls",
        "st.Ax, st.R, st.L) + Rs - Ls",
    ),
    Mutation(
        "one-stream",
        "both angles drawn from one random stream",
        "granwarp/model/angle_field.py",
        "a2 = f.theta_min + f.theta_span * site_uniform(key, STREAM_THETA2)",
        "a2 = f.theta_min + f.theta_span * site_uniform(key, STREAM_THETA1)",
    ),
    Mutation(
        "key-without-pile",
        "the pile index missing from the random field's key",
        "granwarp/model/hash.py",
        "h = _mix(h ^ wp.uint32(pile))",
        "h = _mix(h)",
    ),
    Mutation(
        "stress-window-shifted",
        "stress windows shifted by half a window",
        "granwarp/observables/stress.py",
        "return (k + n + 2 * n * out.stress.w0) // (2 * n)",
        "return (k + 2 * n * out.stress.w0) // (2 * n)",
        needs=r"stress|sigma",
    ),
    Mutation(
        "mc-without-4",
        "the Mohr-Coulomb ratio without the factor 4 of sigma_xy^2",
        "granwarp/observables/stress.py",
        "return ((a - b) ** 2 + 4 * c * c) / (a + b) ** 2",
        "return ((a - b) ** 2 + c * c) / (a + b) ** 2",
        needs=r"stress|sigma|mc_ratio",
    ),
    Mutation(
        "layer-windows-unwrapped",
        "a layer's wrapped stress window not added to the window at x = 0",
        "granwarp/observables/stress.py",
        'x[:, :, 0] += out.data["stress"]["sums"][:, :, nw]',
        'x[:, :, 0] += 0.0 * out.data["stress"]["sums"][:, :, nw]',
        needs=r"stress|sigma",
    ),
    Mutation(
        "response-sign",
        "the point force applied upward instead of downward",
        "granwarp/observables/response.py",
        "st.V[p, cur + s] = st.V[p, cur + s] + dF * out.response.uy",
        "st.V[p, cur + s] = st.V[p, cur + s] - dF * out.response.uy",
        needs=r"response",
    ),
    Mutation(
        "inner-strict",
        "the inner region abs(x) < r/2 instead of abs(x) <= r/2",
        "granwarp/kernels/lattice.py",
        "if wp.abs(k) > r:",
        "if wp.abs(k) >= r:",
        needs=r"inner|force_distribution|chain|pile-400",
    ),
    Mutation(
        "correlation-over-mean2",
        "the adjacent correlation divided by mean(V)^2 instead of var(V)",
        "granwarp/observables/force_distribution.py",
        "return (m[..., 3] / m[..., 4] - mean**2) / var",
        "return (m[..., 3] / m[..., 4] - mean**2) / mean**2",
        needs=r"force_distribution|correlation|pile-400",
    ),
    Mutation(
        "angle-span-halved",
        "the angles drawn over half their span",
        "granwarp/model/angle_field.py",
        "data.theta_span = wp.float64(params.theta_max - params.theta_min)",
        "data.theta_span = wp.float64(0.5 * (params.theta_max - params.theta_min))",
    ),
    Mutation(
        "fabric-xy-sign",
        "the fabric tensor's n_x n_y of the right-down bond with the wrong sign",
        "granwarp/observables/fabric.py",
        "a[wp.static(o + 3)] - wp.float64(c.c2 * c.s2)",
        "a[wp.static(o + 3)] + wp.float64(c.c2 * c.s2)",
        needs=r"fabric",
    ),
    Mutation(
        "repose-from-lambda",
        "the angle of repose atan(lambda), without tan(theta_mean)",
        "granwarp/observables/widths.py",
        "alpha = math.atan(lam * t)",
        "alpha = math.atan(lam)",
        needs=r"alpha",
    ),
)
BY_NAME = {m.name: m for m in MUTATIONS}


def patched(m: Mutation, text: str) -> str:
    """The file's text with the mutation applied; ValueError unless each pattern is there exactly once."""
    olds = (m.old,) if isinstance(m.old, str) else m.old
    news = (m.new,) if isinstance(m.new, str) else m.new
    for old, new in zip(olds, news, strict=True):
        found = text.count(old)
        if found != 1:
            raise ValueError(f"mutation {m.name}: {m.path} holds {old!r} {found} times, expected once")
        text = text.replace(old, new)
    return text


def check(root: Path = ROOT) -> list[str]:
    """Why any mutation does not apply to the source under root (empty: all apply)."""
    problems = []
    for m in MUTATIONS:
        try:
            patched(m, (root / m.path).read_text())
        except (ValueError, OSError) as e:
            problems.append(str(e))
    return problems


def _copy_tree(dest: Path) -> None:
    skip = shutil.ignore_patterns(".venv", ".git", "__pycache__", ".pytest_cache", "_build", "recordings", "*.egg-info")
    for name in ("granwarp", "cli", "tests"):
        shutil.copytree(ROOT / name, dest / name, ignore=skip)
    for name in ("pyproject.toml",):
        shutil.copy2(ROOT / name, dest / name)


def _run_file(copy: Path, test_file: str, timeout: float) -> dict:
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", f"tests/{test_file}"]
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"outcome": "timeout", "seconds": round(time.monotonic() - t0, 1), "detail": ""}
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
    outcome = {0: "passed", 1: "caught"}.get(p.returncode, "error")
    detail = lines[0][:300] if lines else p.stdout.strip().splitlines()[-1:] if p.stdout.strip() else []
    return {
        "outcome": outcome,
        "seconds": round(time.monotonic() - t0, 1),
        "detail": detail if isinstance(detail, str) else " ".join(detail),
    }


def _imports_copy(copy: Path) -> bool:
    env = dict(os.environ, PYTHONPATH=str(copy))
    p = subprocess.run(
        [sys.executable, "-c", "import granwarp; print(granwarp.__file__)"],
        cwd=copy,
        env=env,
        capture_output=True,
        text=True,
    )
    return p.stdout.strip().startswith(str(copy))


def _commit() -> str:
    """The commit the copy is taken from, with "+" when the working tree differs from it."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True
    )
    return head.stdout.strip() + ("+" if dirty.stdout.strip() else "")


def _caught(out: Path, name: str) -> list[str]:
    found = [json.loads(j.read_text()) for j in sorted((out / name).glob("*.json"))] if (out / name).is_dir() else []
    return [r["file"] for r in found if r["outcome"] == "caught"]


def run(out: Path, names: list[str], files: list[str], timeout: float, enough: int = 0) -> None:
    out.mkdir(parents=True, exist_ok=True)
    problems = check()
    if problems:
        sys.exit("\n".join(problems))
    for name in names:
        commit = _commit()
        m = BY_NAME[name] if name != "baseline" else None
        todo = [f for f in files if not (out / name / f"{f}.json").exists()]
        if not todo:
            continue
        with tempfile.TemporaryDirectory(prefix=f"granwarp-mut-{name}-") as tmp:
            copy = Path(tmp)
            _copy_tree(copy)
            if m is not None:
                target = copy / m.path
                target.write_text(patched(m, target.read_text()))
            if not _imports_copy(copy):
                sys.exit(f"{name}: the copy's granwarp is not the one imported; refusing to record")
            for f in todo:
                if m is not None and enough and len(_caught(out, name)) >= enough:
                    break  # the rest stay unrun (recorded as skipped; a later run without --enough fills them)
                if m is not None and m.needs and not re.search(m.needs, (copy / "tests" / f).read_text()):
                    res = {"outcome": "not run", "seconds": 0.0, "detail": f"the file never matches {m.needs!r}"}
                else:
                    res = _run_file(copy, f, timeout)
                res.update(mutation=name, file=f, commit=commit)
                (out / name).mkdir(exist_ok=True)
                (out / name / f"{f}.json").write_text(json.dumps(res) + "\n")
                print(
                    f"{time.strftime('%H:%M:%S')} {name:26s} {f:32s} {res['outcome']:8s} {res['seconds']:7.1f} s",
                    flush=True,
                )


def collect(out: Path) -> dict:
    """The record: per mutation, each file's outcome (and the baseline's), from the run's folder."""
    rec = {"files": [], "baseline": {}, "mutations": {}}
    files = set()
    for d in sorted(out.iterdir()):
        if not d.is_dir():
            continue
        for j in sorted(d.glob("*.json")):
            r = json.loads(j.read_text())
            files.add(r["file"])
            if r["mutation"] == "baseline":
                rec["baseline"][r["file"]] = r["outcome"]
            else:
                rec["mutations"].setdefault(r["mutation"], {})[r["file"]] = r["outcome"]
    rec["files"] = [f for f in PHYSICS_FILES if f in files]
    # a file a restricted run (--files) left out is recorded as skipped
    rec["mutations"] = {
        m.name: {f: rec["mutations"][m.name].get(f, "skipped") for f in rec["files"]}
        for m in MUTATIONS
        if m.name in rec["mutations"]
    }
    return rec


def catching(rec: dict, name: str) -> list[str]:
    return [f for f in rec["files"] if rec["mutations"].get(name, {}).get(f) == "caught"]


def table(rec: dict) -> str:
    """The markdown table of docs/testing.md: each mutation, the rule it breaks, the files that catch it."""
    rows = [
        "| mutation | the rule broken | caught by (each file run alone) | of the files run |",
        "| --- | --- | --- | --- |",
    ]
    for m in MUTATIONS:
        got = rec["mutations"].get(m.name)
        if got is None:
            rows.append(f"| `{m.name}` | {m.rule} | not run | - |")
            continue
        by = catching(rec, m.name)
        names = ", ".join(f"`{f.removesuffix('.py')}`" for f in by) or "**none**"
        ran = sum(1 for o in got.values() if o not in ("not run", "skipped"))
        rows.append(f"| `{m.name}` | {m.rule} | {names} | {len(by)} of {ran} |")
    return "\n".join(rows)


def write_table(rec: dict, page: Path = PAGE) -> None:
    text = page.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    page.write_text(f"{head}{BEGIN}\n{table(rec)}\n{END}{tail}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("check")
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--mutations", nargs="*", default=["baseline"] + [m.name for m in MUTATIONS])
    r.add_argument("--files", nargs="*", default=list(PHYSICS_FILES))
    r.add_argument("--timeout", type=float, default=1200.0)
    r.add_argument("--enough", type=int, default=0, help="stop a mutation once this many files caught it (0: never)")
    c = sub.add_parser("collect")
    c.add_argument("--out", type=Path, required=True)
    sub.add_parser("table")
    a = ap.parse_args()
    if a.cmd == "check":
        problems = check()
        print("\n".join(problems) or f"all {len(MUTATIONS)} mutations apply")
        sys.exit(1 if problems else 0)
    if a.cmd == "run":
        run(a.out, a.mutations, [f for f in a.files if (ROOT / "tests" / f).exists()], a.timeout, a.enough)
    elif a.cmd == "collect":
        RECORD.write_text(json.dumps(collect(a.out), indent=1) + "\n")
        print(f"wrote {RECORD}")
    else:
        write_table(json.loads(RECORD.read_text()))
        print(f"wrote the table of {PAGE}")


if __name__ == "__main__":
    main()
