#!/bin/sh
# The disorder atlas (issue 29) on the CPU, one scene after another, resumable: every finished shard of
# piles is checkpointed under recordings/atlas/<scene>.shards/local/, so running this script again
# solves only what is missing, and a larger pile count adds piles to the finished shards.
#
#   nohup nice -n 10 sh benchmarks/atlas_run.sh > recordings/atlas/run.log 2>&1 &
#
# Phase 1 gives every range a first ensemble (all ranges covered early); phase 2 extends each to the
# scene's own `runs`. GRANWARP (default: granwarp) is the command that runs a scene.
G=${GRANWARP:-granwarp}
OUT=${ATLAS_OUT:-recordings/atlas}
run() {  # scene, piles (empty: the scene's runs), piles per shard
    echo "== $(date -u +%H:%M:%S) $1 ${2:-scene runs}"
    $G simulate "$1" --out "$OUT" ${2:+--runs $2} --checkpoint --shard-piles "$3" --overwrite --no-record -q \
        || echo "!! $1 failed (status $?)"
}
if [ "${ATLAS_PHASE:-1}" -le 1 ]; then
    run atlas-w00 "" 2
    for s in atlas-w15 atlas-w05 atlas-w10 atlas-w20 atlas-w25 atlas-w30 \
             atlas-c35-w15 atlas-c55-w15 atlas-c35-w25 atlas-c55-w25; do run $s 64 16; done
    run atlas-w35 48 16
    run atlas-w40 32 8
    run atlas-w44 16 8
fi
for s in atlas-w15 atlas-w05 atlas-w10 atlas-w20 atlas-w25 atlas-w30 \
         atlas-c35-w15 atlas-c55-w15 atlas-c35-w25 atlas-c55-w25 atlas-w35; do run $s "" 16; done
run atlas-w40 "" 8
run atlas-w44 "" 8
echo "== $(date -u +%H:%M:%S) done"
