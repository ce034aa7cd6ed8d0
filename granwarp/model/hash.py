"""The site hash on the device: uniforms as a pure function of (seed, pile, r, k, stream).

It is a counter-based hash, not a stateful generator, so what an angle field draws at a site does not
depend on the order in which sites, rows or piles are visited: the same pile comes out of any backend,
strategy, batch or shard. Its constants and its host twin (bit for bit) are core/random_field.py.
"""

import warp as wp

from ..core.random_field import _GOLD, _M, K_OFFSET


@wp.func
def _mix(h: wp.uint32) -> wp.uint32:
    h = ((h >> wp.uint32(16)) ^ h) * wp.uint32(_M)
    h = ((h >> wp.uint32(16)) ^ h) * wp.uint32(_M)
    h = (h >> wp.uint32(16)) ^ h
    return h


@wp.func
def site_key(seed: wp.uint32, pile: wp.int32, r: wp.int32, k: wp.int32) -> wp.uint32:
    h = _mix(seed ^ wp.uint32(_GOLD))
    h = _mix(h ^ wp.uint32(pile))
    h = _mix(h ^ wp.uint32(r))
    h = _mix(h ^ wp.uint32(k + K_OFFSET))
    return h


@wp.func
def site_uniform(key: wp.uint32, stream: wp.int32) -> wp.float64:
    """Uniform on [0, 1) with 53 random bits, from two hashed words of the site's key."""
    a = _mix(key + wp.uint32(2 * stream + 1) * wp.uint32(_GOLD))
    b = _mix(key + wp.uint32(2 * stream + 2) * wp.uint32(_GOLD))
    hi = wp.float64(a >> wp.uint32(5))
    lo = wp.float64(b >> wp.uint32(6))
    return (hi * wp.float64(67108864.0) + lo) * wp.float64(1.1102230246251565e-16)
