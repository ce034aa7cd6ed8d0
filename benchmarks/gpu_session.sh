#!/bin/bash
# One GPU session's measurements on the lent device machine (../shared/DEVICE.md), after Warp is staged
# in /root/stage (call 1 copies .devstage/warp.tar.xz.part-aa there; call 2 runs `stage` first):
#
#   bash benchmarks/gpu_session.sh [stage] test            # tests/test_gpu.py, the exact-sum GPU path first
#   bash benchmarks/gpu_session.sh [stage] exact           # only the exact-sum GPU test
#   bash benchmarks/gpu_session.sh [stage] tune [ARGS...]  # benchmarks/gpu_tune.py on this tree
#   bash benchmarks/gpu_session.sh tune-old DIR [ARGS...]  # the same on an older tree copied to DIR
#                                                          # (untracked, inside the repository, so it travels)
#   bash benchmarks/gpu_session.sh [stage] ab ARGS...      # benchmarks/gpu_ab.py, old = gpu_old/ (an older tree
#                                                          # exported there: git archive dd16c64 granwarp cli benchmarks)
#   bash benchmarks/gpu_session.sh [stage] caveats CONFIG...  # benchmarks/caveats.py run --backend cuda for these
#                                                          # configurations (8 groups each), then the summaries
#                                                          # packed into $OUT/caveats-gpu.tgz.part-*
#   bash benchmarks/gpu_session.sh [stage] profile [ROWS PILES]  # phases timed, then Nsight Compute on the
#                                                          # plain rows' kernel at depth (gpu_profile.py)
# Logs and results go under $OUT. Each step has its own timeout inside the 600 s a call may run.
set -u
if [ "${1:-}" = stage ]; then
  cp .devstage/warp.tar.xz.part-ab /root/stage/ && (cd /root/stage && cat warp.tar.xz.part-* | xz -d | tar -x && rm warp.tar.xz.part-*)
  shift
fi
test -d /root/stage/warp || { echo "no Warp in /root/stage: stage it first (../shared/DEVICE.md)"; exit 3; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
ROOT=$PWD
mode=${1:-test}; shift || true
case $mode in
  test)
    # TEST_TREE: another tree inside this one to test (e.g. gpu_base: a commit exported there)
    (cd "${TEST_TREE:-.}" && export PYTHONPATH=/root/stage:$PWD
     timeout 60 python -m pytest -q tests/test_gpu.py::test_exact_sums_on_the_gpu_are_the_cpu_bits -p no:cacheprovider 2>&1 | tail -5
     timeout 200 python -m pytest -q tests/test_gpu.py -k "not exact" -p no:cacheprovider --durations=5 2>&1 | tail -20) | tee "$OUT/test_gpu.log" ;;
  exact)
    PYTHONPATH=/root/stage:$ROOT timeout 90 python -m pytest -q tests/test_gpu.py::test_exact_sums_on_the_gpu_are_the_cpu_bits -p no:cacheprovider 2>&1 | tail -5 | tee "$OUT/test_exact.log" ;;
  tune)
    mkdir -p "$OUT/new"
    PYTHONPATH=/root/stage:$ROOT timeout ${TUNE_TIMEOUT:-400} python benchmarks/gpu_tune.py --out "$OUT/new" "$@" 2>&1 | tee "$OUT/new/tune.log" ;;
  tune-old)
    old=$1; shift
    mkdir -p "$OUT/old"
    (cd "$old" && PYTHONPATH=/root/stage:$PWD timeout 400 python benchmarks/gpu_tune.py --out "$OUT/old" "$@" 2>&1 | tee "$OUT/old/tune.log") ;;
  ab)
    cut=(); [ -d "$ROOT/gpu_base" ] && cut=(--tree base=$ROOT/gpu_base)
    STAGE=/root/stage timeout ${AB_TIMEOUT:-560} python benchmarks/gpu_ab.py --tree old=$ROOT/gpu_old --tree new=$ROOT "${cut[@]}" --out "$OUT" "$@" 2>&1 | tee "$OUT/ab.log" ;;
  caveats)
    # the CLI as the caveats script calls it, from this tree (nothing is installed there);
    # CAVEATS_RUNS: piles per group (default the scenes' 32)
    mkdir -p /tmp/gwbin && printf '#!/bin/sh\nexec python3 -m cli.main "$@"\n' > /tmp/gwbin/granwarp && chmod +x /tmp/gwbin/granwarp
    export PATH=/tmp/gwbin:$PATH PYTHONPATH=/root/stage:$ROOT PYTHONUNBUFFERED=1
    root=/tmp/caveats-gpu${CAVEATS_RUNS:-}
    timeout ${CAVEATS_TIMEOUT:-540} python3 benchmarks/caveats.py run --backend cuda --root $root ${CAVEATS_RUNS:+--runs $CAVEATS_RUNS} --configs "$@" 2>&1 | tee "$OUT/caveats-gpu.log"
    # at most 16 MiB a file comes back
    (cd $root && tar -czf - --exclude '*.tmp*' . | split -b 15m - "$OUT/caveats-gpu.tgz.part-") && ls -la "$OUT" ;;
  profile)
    rows=${1:-2000}; piles=${2:-396}
    export PYTHONPATH=/root/stage:$ROOT
    timeout 150 python benchmarks/gpu_profile.py --rows "$rows" --piles "$piles" --phases --out "$OUT" 2>&1 | tee "$OUT/phases.log"
    NCU=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
    if [ -z "$NCU" ]; then echo "no ncu here"; exit 0; fi
    timeout 300 "$NCU" -k regex:block_sweep --launch-count 1 --import-source yes \
      --section LaunchStats --section Occupancy --section SpeedOfLight --section MemoryWorkloadAnalysis \
      --section MemoryWorkloadAnalysis_Tables --section WarpStateStats --section SchedulerStats \
      --section InstructionStats --section SourceCounters -o "$OUT/sweep" \
      python benchmarks/gpu_profile.py --rows "$rows" --piles "$piles" > "$OUT/ncu_run.log" 2>&1
    tail -3 "$OUT/ncu_run.log"
    "$NCU" -i "$OUT/sweep.ncu-rep" --print-details all > "$OUT/ncu_details.txt" 2>&1
    "$NCU" -i "$OUT/sweep.ncu-rep" --page raw --csv > "$OUT/ncu_raw.csv" 2>&1
    "$NCU" -i "$OUT/sweep.ncu-rep" --page source --csv --print-source sass > "$OUT/ncu_sass.csv" 2>"$OUT/ncu_sass.err"
    "$NCU" -i "$OUT/sweep.ncu-rep" --page source --csv --print-source cuda,sass > "$OUT/ncu_cuda_sass.csv" 2>>"$OUT/ncu_sass.err"
    mkdir -p "$OUT/cu" && find "$HOME/.cache/warp" /tmp -name "*.cu" -newer "$OUT/phases.log" 2>/dev/null | head -8 | xargs -r -I{} cp {} "$OUT/cu/"
    gzip -f "$OUT"/ncu_*.csv 2>/dev/null
    grep -E "Registers Per|Achieved Occupancy|Theoretical Occupancy|Memory Throughput|DRAM Throughput|L1/TEX Hit|L2 Hit|Warp Cycles Per Issued|Stall|Issued Warp|Duration" "$OUT/ncu_details.txt" | head -60 ;;
  *) echo "unknown step $mode (test, exact, tune, tune-old, ab, profile)"; exit 2 ;;
esac
