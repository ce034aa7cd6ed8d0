"""granwarp: Narayan's vector lattice model of stresses in granular piles, on NVIDIA Warp.

Public API:
    load_scene, parse_scene, Scene      -- scenes (TOML) and their validation
    simulate, Result                    -- run an ensemble, get merged observables back
    solve_pile, RowForces               -- one pile from chosen angles (the seam for independent checks)
    write_summary                       -- the HDF5 summary of a Result
    simulate_response, write_response   -- the response to a point force (RESPONSE.md)
    angles_numpy, pile_field            -- the random field, on the host, bit for bit as the kernels draw it
    SceneError, SolverError, GranwarpError
"""

__version__ = "0.1.0"

from .errors import GranwarpError, SceneError, SolverError
from .field import angles_numpy, pile_field
from .io import write_summary
from .scene import DEFAULT_SCENE, Scene, builtin_scene_names, load_scene, parse_scene
from .response import simulate_response, write_response
from .simulate import Result, simulate
from .solve import RowForces, solve_pile

__all__ = [
    "DEFAULT_SCENE", "GranwarpError", "Result", "RowForces", "Scene", "SceneError", "SolverError",
    "angles_numpy", "builtin_scene_names", "load_scene", "parse_scene", "pile_field", "simulate",
    "simulate_response", "solve_pile", "write_response", "write_summary", "__version__",
]
