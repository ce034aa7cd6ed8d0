"""granwarp: Narayan's vector lattice model of stresses in granular piles, on NVIDIA Warp.

Public API:
    load_scene, parse_scene, Scene      -- scenes (TOML) and their validation
    simulate, Result                    -- run an ensemble, get merged observables back
    solve_pile, RowForces               -- one pile from chosen angles (the seam for independent checks)
    write_summary                       -- the HDF5 summary of a Result (Result.to_xarray: the same, as xarray)
    run, save, sweep, Saved, SubRun     -- a run written as `granwarp simulate` writes it (the output checked
                                           first, another run's file refused, the lock, the pair commit),
                                           a result saved so, and the sub-runs of a scene's [sweep]
    open_result                         -- any file granwarp writes as one xarray Dataset (a sweep's as a
                                           DataTree over the grid of its swept keys)
    analyse, read_networks, save_analysis -- a summary's stored networks analysed again (other chain factor,
                                           stress window, depths), without simulating; their VTU dump
    define_units                        -- granwarp's units (grain_weight, grain_diameter) in a pint registry
    jackknife, bootstrap                -- the standard error of any statistic of per-pile tables, over piles
    quantify                            -- a Dataset of a granwarp file as pint quantities in granwarp's units
    simulate_response, write_response   -- the response to a point force (docs/response.md)
    angles_numpy, pile_field            -- an angle field, on the host, bit for bit as the kernels draw it
    SceneError, SolverError, GranwarpError, OutputError
"""

from importlib import import_module
from typing import TYPE_CHECKING

# the public names and the module of each: imported when first used, so that `import granwarp` (and the
# `granwarp` command's first moments, before it takes Ctrl-C and SIGTERM in hand) loads no Warp or NumPy
_WHERE = {
    "GranwarpError": ".core.errors",
    "SceneError": ".core.errors",
    "SolverError": ".core.errors",
    "angles_numpy": ".model",
    "pile_field": ".model",
    "__version__": ".core.version",
    "open_result": ".io.summary",
    "quantify": ".io.summary",
    "analyse": ".workflows.analyse",
    "read_networks": ".workflows.analyse",
    "save_analysis": ".workflows.analyse",
    "write_summary": ".io.summary",
    "DEFAULT_SCENE": ".scene",
    "Scene": ".scene",
    "builtin_scene_names": ".scene",
    "load_scene": ".scene",
    "parse_scene": ".scene",
    "define_units": ".stats.variables",
    "bootstrap": ".stats.resample",
    "jackknife": ".stats.resample",
    "simulate_response": ".workflows.response",
    "write_response": ".workflows.response",
    "Result": ".workflows.simulate",
    "simulate": ".workflows.simulate",
    "RowForces": ".workflows.solve",
    "solve_pile": ".workflows.solve",
    "OutputError": ".core.errors",
    "Saved": ".workflows.run",
    "SubRun": ".workflows.run",
    "run": ".workflows.run",
    "save": ".workflows.run",
    "sweep": ".workflows.run",
}

__all__ = [
    "DEFAULT_SCENE",
    "GranwarpError",
    "OutputError",
    "Result",
    "RowForces",
    "Saved",
    "Scene",
    "SceneError",
    "SolverError",
    "SubRun",
    "analyse",
    "angles_numpy",
    "bootstrap",
    "builtin_scene_names",
    "define_units",
    "jackknife",
    "load_scene",
    "open_result",
    "quantify",
    "parse_scene",
    "pile_field",
    "read_networks",
    "run",
    "save",
    "save_analysis",
    "simulate",
    "simulate_response",
    "solve_pile",
    "sweep",
    "write_response",
    "write_summary",
    "__version__",
]


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'granwarp' has no attribute {name!r}")
    value = getattr(import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


if TYPE_CHECKING:
    from .core.errors import GranwarpError, OutputError, SceneError, SolverError
    from .core.version import __version__
    from .io.summary import open_result, quantify, write_summary
    from .model import angles_numpy, pile_field
    from .scene import DEFAULT_SCENE, Scene, builtin_scene_names, load_scene, parse_scene
    from .stats.resample import bootstrap, jackknife
    from .stats.variables import define_units
    from .workflows.analyse import analyse, read_networks, save_analysis
    from .workflows.response import simulate_response, write_response
    from .workflows.run import Saved, SubRun, run, save, sweep
    from .workflows.simulate import Result, simulate
    from .workflows.solve import RowForces, solve_pile
