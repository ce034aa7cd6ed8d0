"""`granwarp info`: versions, Warp's backends and devices, Warp's kernel cache (and --clear-cache)."""

from __future__ import annotations

import json

import typer

from .app import app


def _size(n: int) -> str:
    for unit in ("bytes", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000
    return ""


def _device(d: dict) -> str:
    if d["kind"] == "cuda":
        return f"{d['name']}, {d['arch']}, {d['multiprocessors']} multiprocessors, {d['memory_bytes'] / 2**30:.1f} GiB"
    return f"{d['name']} ({d['machine']})"


def _text(facts: dict) -> list[str]:
    lines = [f"{name:9s}{v if v is not None else 'not installed'}" for name, v in facts["versions"].items()]
    b = facts["backends"]
    lines.append(
        "backends: cpu "
        + ("yes" if b["cpu"] else "no")
        + ", cuda "
        + ("yes" if b["cuda"] else "no (no CUDA driver or GPU found)")
    )
    lines.append("devices:")
    lines += [f"  {d['alias']:8s}{_device(d)}" for d in facts["devices"]]
    c = facts["kernel_cache"]
    lines.append(f"kernel cache: {c['path']}")
    lines.append(f"  {c['modules']} kernel folders, {c['files']} files, {_size(c['bytes'])}")
    if c["others"]:
        lines.append(f"  and {len(c['others'])} other entries, not Warp's kernel folders: {', '.join(c['others'])}")
    return lines


@app.command()
def info(
    clear_cache: bool = typer.Option(
        False,
        "--clear-cache",
        help="remove Warp's kernel folders from its kernel cache (no question asked; nothing else is removed)",
    ),
    as_json: bool = typer.Option(False, "--json", help="print the same as one JSON object, for scripts"),
) -> None:
    """The versions of granwarp, Warp, NumPy, h5py, rerun and xarray, the Warp backends and devices seen
    here, and Warp's kernel cache: its folder and size. --clear-cache empties it (kernels are built
    again on the next run)."""
    from granwarp.workflows import info as i

    cleared = i.clear_kernel_cache() if clear_cache else None
    facts = i.info()
    if cleared is not None:
        removed, left = cleared
        facts["removed"] = [{"path": str(p), "files": n, "bytes": b} for p, n, b in removed]
        facts["left"] = left
    if as_json:
        typer.echo(json.dumps(facts, indent=2))
        return
    if cleared is not None:
        for p, n, b in removed:
            typer.echo(f"removed {p} ({n} files, {_size(b)})")
        total = sum(b for _, _, b in removed)
        typer.echo(
            f"removed {len(removed)} kernel folders, {_size(total)}" if removed else "no kernel folders to remove"
        )
        for why in left:
            typer.echo(f"left {why}")
    typer.echo("\n".join(_text(facts)))
