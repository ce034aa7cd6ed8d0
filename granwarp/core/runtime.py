"""Warp's initialisation, once and quietly, for every layer that launches or builds kernels."""

import os
import sys

import warp as wp

_initialised = False



def init_warp() -> None:
    """Initialise Warp once, quietly: no banner, no module-load lines, and no driver warning on a
    machine without a GPU (granwarp says so itself when a scene asks for cuda)."""
    global _initialised
    if _initialised:
        return
    wp.config.log_level = wp.LOG_WARNING
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    _initialised = True

