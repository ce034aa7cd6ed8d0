"""The site hash of SPEC section 2: its constants and streams, and its host twin in NumPy.

The device functions (model/hash.py) hash (seed, pile, r, k) into a site's key and draw uniforms from
it on numbered streams; `site_key_numpy` and `site_uniform_numpy` do the same on the host, bit for bit.
The angle fields (model/) draw from them, and their host twins (`granwarp.model.pile_field`) let tests
build the field of a pile independently and feed it to `solve_pile`.
"""

from __future__ import annotations

import numpy as np

# Offset that makes negative k non-negative before hashing (|k| stays far below it).
K_OFFSET = 1 << 30
# Streams of the field: one per random quantity drawn at a site.
STREAM_THETA1 = 0
STREAM_THETA2 = 1
STREAM_Q = 2
STREAM_XI_X = 3  # the displaced field: a grain's displacement along x and y
STREAM_XI_Y = 4
STREAM_TILT = 5  # the tilted links: the angle of the link from a site to its right neighbour

_M = 0x45D9F3B  # multiplier of the 32-bit integer hash (below 2**31: Warp types it as int32 otherwise)
_GOLD = 0x3C6EF372


def _mix_np(h: np.ndarray) -> np.ndarray:
    h = h.astype(np.uint32)
    with np.errstate(over="ignore"):
        h = ((h >> np.uint32(16)) ^ h) * np.uint32(_M)
        h = ((h >> np.uint32(16)) ^ h) * np.uint32(_M)
    return (h >> np.uint32(16)) ^ h


def site_key_numpy(seed: int, pile, r, k) -> np.ndarray:
    pile, r, k = np.broadcast_arrays(np.asarray(pile), np.asarray(r), np.asarray(k))
    h = _mix_np(np.full(pile.shape, (seed ^ _GOLD) & 0xFFFFFFFF, dtype=np.uint32))
    h = _mix_np(h ^ pile.astype(np.int64).astype(np.uint32))
    h = _mix_np(h ^ r.astype(np.int64).astype(np.uint32))
    return _mix_np(h ^ (k.astype(np.int64) + K_OFFSET).astype(np.uint32))


def site_uniform_numpy(key: np.ndarray, stream: int) -> np.ndarray:
    with np.errstate(over="ignore"):
        a = _mix_np(key + np.uint32(2 * stream + 1) * np.uint32(_GOLD))
        b = _mix_np(key + np.uint32(2 * stream + 2) * np.uint32(_GOLD))
    return ((a >> np.uint32(5)).astype(np.float64) * 67108864.0 + (b >> np.uint32(6))) * 1.1102230246251565e-16
