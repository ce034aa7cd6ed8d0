"""Registers per thread of the CUDA block sweep, without a GPU: compile for sm_90 here and ask ptxas.

    python benchmarks/kernel_registers.py [--precision float64] [--block-dim 128] [--max-registers 0] [--tilt 0]

Warp compiles the kernel to PTX with its bundled NVRTC (no device needed, wp.compile_aot_module);
ptxas (CUDA toolkit, on PATH) assembles it for sm_90 and reports registers and spills. The PTX's
.version is lowered to what the local ptxas knows (the kernel uses nothing newer). For each kernel the
engine builds (engine.batch.row_plans: the rows without measured observables, and the measured rows), and
the occupancy its registers allow on an H100 (65536 registers per SM, 2048 threads). Measured on the GPU
(benchmarks/gpu_tune.py) the counts agree: 255 for the full plan.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import tempfile

import warp as wp

import granwarp as gw
from granwarp.core.runtime import init_warp
from granwarp.engine.batch import row_plans
from granwarp.kernels.block import block_kernel
from granwarp.observables import REGISTRY

OBS = "stress = true\nforce_distribution = true\nchains = true\n"


def sm90_ptx(kernel, folder: str) -> str:
    """The kernel's PTX for sm_90 in `folder`, its .version lowered to what the local ptxas knows."""
    paths = wp.compile_aot_module(kernel.module, arch=90, module_dir=folder, use_ptx=True)
    ptx = next(str(p) for p in paths if str(p).endswith(".ptx"))
    data = open(ptx, "rb").read().replace(b"\0", b"")
    data = re.sub(rb"^\.version \d+\.\d+", b".version 9.0", data, count=1, flags=re.M)
    fixed = os.path.join(folder, "k.ptx")
    open(fixed, "wb").write(data)
    return fixed


def registers(plan, block_dim: int, max_registers: int) -> tuple[int, str]:
    k = block_kernel(plan, REGISTRY, block_dim, max_registers)
    d = tempfile.mkdtemp(prefix="gw-ptx-")
    try:
        fixed = sm90_ptx(k, d)
        out = subprocess.run(
            ["ptxas", "-arch=sm_90", "-v", fixed, "-o", os.devnull], capture_output=True, text=True
        ).stderr
    finally:
        shutil.rmtree(d, ignore_errors=True)
    used = [line for line in out.splitlines() if "Used" in line][-1]
    spill = next(line for line in out.splitlines() if "spill" in line).split(",", 1)[1].strip()
    return int(re.search(r"Used (\d+) registers", used).group(1)), spill


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--precision", default="float64")
    ap.add_argument("--block-dim", type=int, default=128)
    ap.add_argument("--max-registers", type=int, default=0)
    ap.add_argument("--tilt", type=float, default=0.0, help="contact.tilt_deg: links at an angle (0: horizontal)")
    a = ap.parse_args()
    if shutil.which("ptxas") is None:
        raise SystemExit("needs ptxas (the CUDA toolkit) on PATH")
    init_warp()
    tilt = f"[contact]\ntilt_deg = {a.tilt}\n" if a.tilt else ""
    s = gw.parse_scene(
        f'name = "r"\nrows = 100\nruns = 2\n{tilt}[observables]\n{OBS}[run]\nprecision = "{a.precision}"\n'
    )
    plain, full = row_plans(s.plan())
    for name, plan in (("rows without measured observables", plain), ("measured rows and the bottom row", full)):
        show(name, plan, a)


def show(name, plan, a) -> None:
    regs, spill = registers(plan, a.block_dim, a.max_registers)
    warp_regs = -(-regs * 32 // 256) * 256  # allocated per warp in units of 256
    blocks = min(65536 // (warp_regs * (a.block_dim // 32)), 2048 // a.block_dim)
    print(
        f"  {name}: {regs} registers ({spill}); {blocks} blocks of {a.block_dim} per SM, "
        f"occupancy {100 * blocks * a.block_dim / 2048:.1f}%"
    )


if __name__ == "__main__":
    main()
