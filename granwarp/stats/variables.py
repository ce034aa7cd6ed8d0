"""Every variable and coordinate granwarp writes: its unit, a short name and a description, in one table
(VARIABLES, FAMILIES, COORDINATES) that the file writers read, and the units granwarp's numbers are in.

Forces are in units of the grain weight W and lengths in grain diameters d. Neither is a unit UDUNITS
knows ("W" would read as watts), so a file's `units` attribute (what CF tools and UDUNITS read) holds
"1" for a quantity in those units, and its `granwarp_units` attribute the physical unit in pint's
syntax: "grain_weight", "grain_diameter", "grain_weight grain_diameter-1" (a 2D stress), "1". Every
file declares the two units in its `units_definitions` attribute (pint definitions, one a line);
`define_units` adds them to a pint registry and `pint_units` reads a variable's unit from its
attributes, so pint gives a force in grain_weight, not a plain number.

A variable's attributes come from its row here (engine/dataset.py's `table` applies them): an
observable or workflow builds `Var(dims, data)` and adds a row for each new name. `NAME_se`, the
standard error of NAME, takes NAME's unit and the `error` of NAME's row (how it is estimated).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Var:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Meaning:
    """units: pint's name of the unit (granwarp's units, or one UDUNITS knows: "1", "degree", "s");
    None for CF bounds, which take their coordinate's. long_name: a few words (a plot's label).
    description: the sentence. error: how NAME_se, its standard error, is estimated."""

    units: str | None
    long_name: str
    description: str = ""
    error: str = "standard error over piles"


# granwarp's own dimensions: neither is a multiple of a unit pint knows, so each is its own base unit
UNITS_DEFINITIONS = "grain_weight = [grain_weight]\ngrain_diameter = [grain_diameter]"
GRAIN_UNITS = ("grain_weight", "grain_diameter")

W, D, STRESS = "grain_weight", "grain_diameter", "grain_weight grain_diameter-1"
DELTA = "standard error over piles, delta method"
_M = Meaning

# dimension -> its coordinate's meaning, and its CF axis ("" where it is not a spatial direction)
COORDINATES: dict[str, tuple[Meaning, str]] = {
    "row": (_M("1", "row index", "row index r of the lattice, 0 at the apex, counted down"), ""),
    "x": (_M(D, "x", "horizontal position x = k / 2 of a site, 0 under the apex"), "X"),
    "depth": (_M("1", "depth (rows)", "a measured row, counted 1 .. rows from the top (row index depth - 1)"), ""),
    "window": (_M(D, "window centre x", "centre x of a window of sites the stress is averaged over"), "X"),
    "f_linear": (_M("1", "f (linear bins)", "centre of a linear bin of f = V / <V>"), ""),
    "f_log": (_M("1", "f (log bins)", "geometric centre of a logarithmic bin of f = V / <V>"), ""),
    "v_bin": (
        _M(
            "1",
            "V / v_scale, bin lower edge",
            "lower edge of a slot of the fine histogram of V / v_scale: slot 0 holds [0, 2^-10), the next "
            "2048 per octave are log2 bins up to 2^6, the last holds [2^6, infinity) (the overflow)",
        ),
        "",
    ),
    "bnd": (_M("1", "bin end", "the two ends of a bin (0: lower, 1: upper), the second dimension of CF bounds"), ""),
    "pile": (_M("1", "pile index", "a pile's index (with the seed, its random field) in a per-pile table"), ""),
    "pile_window": (_M(D, "window centre x", "centre x of a window of sites of a per-pile profile"), "X"),
    "v_coarse": (
        _M(
            "1",
            "V / v_scale, coarse bin",
            "lower edge of a slot of the per-pile histogram of V / v_scale: 16 log2 bins per octave (the fine "
            "histogram's 128 to one), slot 0 below them, the last the overflow",
        ),
        "",
    ),
    "site": (_M("1", "network site", "a site of a stored pile network, the piles' rows one after another"), ""),
    "model": (_M("1", "model index", "the model a slice belongs to (model_name names it)"), ""),
    "sweep": (_M("1", "sub-run", "a sub-run of a parameter sweep (sweep_group names its group)"), ""),
    "force": (_M(W, "dF", "magnitude dF of the extra force of a response run"), ""),
    "piles": (_M("1", "ensemble size", "number of piles N of a run of the accuracy study"), ""),
    "tolerance": (_M("1", "fixpoint tolerance", "fixpoint tolerance, relative to a row's largest V"), ""),
    "rows": (_M("1", "rows of the pile", "the number of rows of the piles of a run of the depth study"), ""),
}

VARIABLES: dict[str, Meaning] = {
    # per-pile tables (observables.per_pile): a pile's own numbers, exact for it (EXACT)
    "pile_width": _M("1", "pile's row width", "sites in row r of the pile"),
    "pile_width_bottom": _M("1", "pile's bottom width", "sites in the bottom row of the pile"),
    "pile_lambda": _M("1", "pile's lambda", "M / w(M - 1) of the pile (the file's lambda is M / <w(M - 1)>)"),
    "pile_floor_fx": _M(W, "pile's floor f_x", "the pile's floor force f_x, summed over a window / its sites"),
    "pile_floor_fy": _M(W, "pile's floor f_y", "the pile's floor force f_y, summed over a window / its sites"),
    "pile_sigma_xx": _M(STRESS, "pile's sigma_xx", "the pile's stress sigma_xx in a window of sites"),
    "pile_sigma_yy": _M(STRESS, "pile's sigma_yy", "the pile's stress sigma_yy in a window of sites"),
    "pile_sigma_xy": _M(STRESS, "pile's sigma_xy", "the pile's stress sigma_xy in a window of sites"),
    "pile_inner_sites": _M("1", "pile's inner sites", "the pile's inner sites at the depth"),
    "pile_v_sum": _M(W, "pile's sum of V", "sum of V over the pile's inner sites at the depth"),
    "pile_v2_sum": _M(f"{W}^2", "pile's sum of V^2", "sum of V^2 over the pile's inner sites at the depth"),
    "pile_vv_sum": _M(
        f"{W}^2", "pile's sum of V V'", "sum of V V' over adjacent pairs of the pile's inner sites at the depth"
    ),
    "pile_pairs": _M("1", "pile's adjacent pairs", "adjacent pairs of the pile's inner sites at the depth"),
    "pile_arching_sites": _M("1", "pile's sites with V = W", "the pile's inner sites at the depth with V = W"),
    "pile_v_histogram": _M("1", "pile's histogram of V", "the pile's inner sites by V / v_scale, coarse log2 bins"),
    "pile_rolled": _M("1", "pile's rolling sites", "sites of row r of the pile that roll"),
    "pile_chain_bonds": _M("1", "pile's chain bonds", "chain bonds of row r of the pile"),
    "pile_chain_bonds_inner": _M(
        "1", "pile's inner chain bonds", "chain bonds of the inner sites of row r of the pile"
    ),
    # widths
    "width_mean": _M("1", "mean row width", "mean number of sites in row r, <w(r)>"),
    "lambda_row": _M("1", "lambda(r)", "lambda(r) = (r + 1) / <w(r)>", DELTA),
    "lambda": _M("1", "lambda", "lambda = M / <w(M - 1)> at the bottom row (M rows)", DELTA),
    "alpha_deg": _M("degree", "angle of repose", "angle of repose alpha, tan(alpha) = lambda tan(theta_mean)", DELTA),
    # floor
    "floor_fx": _M(W, "floor force f_x", "horizontal floor force f_x = F_x of the bottom-row site at x"),
    "floor_fy": _M(W, "floor force f_y", "vertical floor force f_y = -F_y of the bottom-row site at x"),
    "floor_v": _M(W, "floor load V", "mean vertical load V of the bottom-row grains present at x", DELTA),
    "floor_occupancy": _M("1", "floor occupancy", "fraction of piles with a bottom-row grain at x"),
    "floor_balance_max": _M(
        "1", "floor balance error", "largest |sum of the floor forces - (0, -N W)| / (N W) over the piles"
    ),
    # stress
    "sigma_xx": _M(STRESS, "sigma_xx", "coarse-grained stress sigma_xx, averaged over a window of sites"),
    "sigma_yy": _M(STRESS, "sigma_yy", "coarse-grained stress sigma_yy, averaged over a window of sites"),
    "sigma_xy": _M(STRESS, "sigma_xy", "coarse-grained stress sigma_xy (y up), averaged over a window of sites"),
    "stress_ratio": _M("1", "sigma_xx / sigma_yy", "sigma_xx / sigma_yy of the ensemble-mean stresses", DELTA),
    "mc_ratio": _M(
        "1",
        "Mohr-Coulomb ratio",
        "((s_xx - s_yy)^2 + 4 s_xy^2) / (s_xx + s_yy)^2 of the ensemble-mean stresses",
        DELTA,
    ),
    # force distribution
    "v_mean": _M(W, "mean load <V>", "mean vertical load <V> of the inner sites of the row", DELTA),
    "adjacent_correlation": _M(
        "1", "adjacent load correlation", "(<V_i V_i+1> - <V>^2) / var(V) over inner neighbours", DELTA
    ),
    "arching_weight": _M("1", "P(V = W)", "fraction of inner sites that carry only their own weight", DELTA),
    "pf_linear": _M(
        "1",
        "P(f), linear bins",
        "P(f) of f = V / <V>: the fraction of inner sites in the bin over its width, linear bins",
        "Poisson error of the bin's count",
    ),
    "pf_log": _M(
        "1",
        "P(f), log bins",
        "P(f) of f = V / <V>: the fraction of inner sites in the bin over its width, logarithmic bins",
        "Poisson error of the bin's count",
    ),
    "f_linear_bounds": _M(None, "f_linear bin edges", "lower and upper edge of each linear bin of f (CF bounds)"),
    "f_log_bounds": _M(None, "f_log bin edges", "lower and upper edge of each logarithmic bin of f (CF bounds)"),
    "tail_slope": _M(
        "1",
        "tail slope s",
        "slope s of P(f) ~ exp(-s f) for f > tail_from (the scene's observables.tail_from), maximum "
        "likelihood, s = 1 / mean(f - tail_from)",
        "s / sqrt(n), n the tail_samples",
    ),
    "tail_samples": _M(
        "1", "tail sites", "number n of inner sites with f > tail_from, that the tail slope is fitted to"
    ),
    "v_histogram": _M(
        "1",
        "V / v_scale histogram",
        "counts of inner-site V / v_scale in the slots of v_bin (the sites with V = W are not here but in "
        "arching_weight)",
    ),
    "v_scale": _M(W, "histogram load scale", "the load scale v_scale of the V histogram at each depth"),
    # chains
    "chain_bonds": _M(
        "1",
        "chain bonds",
        "mean number of bonds of row r whose force is above chain_factor (a file attribute) x the row's mean force",
    ),
    "chain_bonds_inner": _M("1", "inner chain bonds", "chain bonds emitted by inner sites (|x| <= r / 2) of row r"),
    "chain_inner_fraction": _M("1", "inner chain fraction", "fraction of all chain bonds that the inner region emits"),
    "inner_site_fraction": _M(
        "1",
        "inner site fraction",
        "fraction of all sites in the inner region (what chains spread evenly over the sites would give)",
    ),
    # fabric
    "fabric_xx": _M("1", "fabric F_xx", "fabric tensor F_xx = <n_x^2> over the load-carrying bonds of row r", DELTA),
    "fabric_yy": _M("1", "fabric F_yy", "fabric tensor F_yy = <n_y^2> over the load-carrying bonds of row r", DELTA),
    "fabric_xy": _M("1", "fabric F_xy", "fabric tensor F_xy = <n_x n_y> over the load-carrying bonds of row r", DELTA),
    "fabric_anisotropy": _M("1", "fabric anisotropy", "F_yy - F_xx of row r", DELTA),
    "carrying_fraction": _M("1", "carrying fraction", "fraction of row r's bonds that carry load", DELTA),
    # diagnostics
    "rolling_fraction": _M("1", "rolling fraction", "fraction of sites in row r that roll (R > 0 or L > 0)"),
    "iterations_mean": _M("1", "mean fixpoint sweeps", "mean rollover fixpoint sweep pairs in row r"),
    "iterations_max": _M("1", "most fixpoint sweeps", "most rollover fixpoint sweep pairs in row r"),
    "residual_max": _M("1", "fixpoint residual", "largest fixpoint residual, relative to its row's largest V"),
    "site_balance_max": _M(
        "1",
        "site balance error",
        "largest force-balance error of a site (its bonds against its load), relative to its row's largest V, "
        "in the run's precision",
    ),
    "reangled_fraction": _M(
        "1", "re-angled fraction", "fraction of sites in row r whose unbroken bond was re-angled (rollover.reangle)"
    ),
    "reangle_passes_mean": _M(
        "1", "mean re-angling passes", "mean re-angling passes in row r that re-angled a site (rollover.reangle)"
    ),
    # stored networks
    "net_pile": _M("1", "pile", "pile index of the site"),
    "net_row": _M("1", "row", "row r of the site"),
    "net_k": _M("1", "lattice index k", "lattice index k of the site (x = k / 2)"),
    "net_V": _M(W, "load V", "vertical load V on the site"),
    "net_Ax": _M(W, "load Ax", "horizontal load Ax on the site from above"),
    "net_f1": _M(W, "left bond force", "force in the site's left-down bond"),
    "net_f2": _M(W, "right bond force", "force in the site's right-down bond"),
    "net_R": _M(W, "right push", "push of the site on its right neighbour"),
    "net_L": _M(W, "left push", "push of the site on its left neighbour"),
    # response
    "response_fy": _M(W, "response dV", "mean vertical response dV = V(dF) - V(0) of the site at x"),
    "response_fx": _M(W, "response dAx", "mean horizontal response dAx = Ax(dF) - Ax(0) of the site at x"),
    "response_fy_spread": _M(W, "dV spread", "pile-to-pile standard deviation of dV"),
    "response_fx_spread": _M(W, "dAx spread", "pile-to-pile standard deviation of dAx"),
    "response_total_fy": _M(W, "row total of dV", "sum over the row of dV (= dF cos(angle))"),
    "response_total_fx": _M(W, "row total of dAx", "sum over the row of dAx (= dF sin(angle))"),
    "response_balance_max": _M(
        "1",
        "response balance error",
        "largest |row total of the response - applied force component| / dF over piles and depths",
    ),
    "response_centre": _M(D, "response centre", "centre of dV relative to the force's x", DELTA),
    "response_width": _M(
        D, "response width", "width of dV: the square root of its second moment about the centre", DELTA
    ),
    "response_peak_left": _M(D, "left peak x", "x of the largest mean dV left of the centre"),
    "response_peak_right": _M(D, "right peak x", "x of the largest mean dV right of the centre"),
    "response_peak_separation": _M(D, "peak separation", "response_peak_right - response_peak_left"),
    "response_changed_fraction": _M(
        "1",
        "changed piles",
        "fraction of piles with another rolling-site count or width in some row above the depth (a lower "
        "bound on those whose rolling pattern changed)",
    ),
    "response_nonlinearity": _M(
        "1",
        "response nonlinearity",
        "sum |<dV>/dF - the smallest force's <dV>/dF| / sum |the smallest force's <dV>/dF|",
    ),
    "response_width_exponent": _M(
        "1",
        "width exponent",
        "a of response_width ~ (depth - response depth)^a, weighted least squares in log-log",
        "standard error of the weighted least-squares fit",
    ),
    "response_half_distance": _M(
        D,
        "half distance",
        "distance from x0 of the centroid of dV over each half (x < x0, x > x0), averaged",
        DELTA,
    ),
    "response_half_distance_exponent": _M(
        "1",
        "half-distance exponent",
        "a of response_half_distance ~ (depth - response depth)^a (1: propagating peaks)",
        "standard error of the weighted least-squares fit",
    ),
    "response_peak_height": _M(
        "1",
        "peak height",
        "the two peaks' mean dV / dF, averaged (the fraction of dF on the peak sites)",
        DELTA,
    ),
    "response_peak_height_exponent": _M(
        "1",
        "peak-height exponent",
        "b of response_peak_height ~ (depth - response depth)^b (-1/2: a peak that broadens diffusively)",
        "standard error of the weighted least-squares fit",
    ),
    "response_bootstrap_groups": _M(
        "1", "bootstrap groups", "groups of piles (pile p in group p mod 20) the errors over runs resample"
    ),
    "response_peak_height_r2": _M("1", "peak height fit R^2", "weighted R^2 of the peak height's power-law fit"),
    "response_edge_weight": _M(
        "1",
        "edge weight",
        "fraction of dF carried by the outer band |x - x0| >= 0.4 t of the light cone (t = depth below the force)",
        DELTA,
    ),
    # compare
    "model_name": _M(None, "model", "the model of each slice along the model dimension (vector, q)"),
    "fpa_sigma_yy": _M(STRESS, "FPA sigma_yy", "FPA wedge sigma_yy at phi = alpha, scaled to the pile's weight"),
    "fpa_sigma_xx": _M(STRESS, "FPA sigma_xx", "FPA wedge sigma_xx at phi = alpha, scaled to the pile's weight"),
    "fpa_sigma_xy": _M(STRESS, "FPA sigma_xy", "FPA wedge sigma_xy (y up) at phi = alpha, scaled to the pile's weight"),
    "fpa_mc_ratio": _M("1", "FPA Mohr-Coulomb ratio", "Mohr-Coulomb ratio of the FPA wedge"),
    "fpa_principal_angle_deg": _M(
        "degree", "FPA principal angle", "angle of the FPA wedge's major principal axis from the vertical"
    ),
    "principal_angle_deg": _M(
        "degree",
        "principal angle",
        "angle of the lattice's major principal stress axis from the vertical, at the deepest measured depth",
    ),
    # sweep
    "sweep_group": _M(None, "sub-run group", "the HDF5 group that holds the sub-run"),
    # study
    "seconds": _M("s", "wall time", "wall time of the run of N piles"),
    "tolerance_seconds": _M("s", "wall time", "wall time of the run at this fixpoint tolerance"),
    "tolerance_sweeps": _M("1", "mean fixpoint sweeps", "mean fixpoint sweep pairs per row at this tolerance"),
    "rows_seconds_per_pile": _M("s", "time per pile", "wall time per pile of the piles of this many rows"),
    "mc_outer": _M(
        "1", "outer Mohr-Coulomb ratio", "Mohr-Coulomb ratio of the outer stress windows of the deepest depth"
    ),
}

# names made from a part: (pattern, meaning); "{unit}" takes the unit of the variable the part names,
# "{key}" the unit of the scene key it names, "{part}" the part itself
FAMILIES: list[tuple[str, Meaning]] = [
    (
        r"(?P<part>response_\w+)_runs_se",
        _M("{unit}", "s.e. over runs", "standard error of {part}, bootstrap over groups of piles"),
    ),
    (r"(?P<part>response_\w+)_bias", _M("{unit}", "bias of {part}", "bias of {part} from noise, bootstrap estimate")),
    (r"bcc_chi2_per_dof", _M("1", "BCC chi^2 per dof", "BCC closure fit: chi^2 per degree of freedom")),
    (r"osl_chi2_per_dof", _M("1", "OSL chi^2 per dof", "OSL closure fit: chi^2 per degree of freedom")),
    (r"bcc_rms_residual", _M("1", "BCC rms residual", "BCC fit: rms of sigma_xx - fit over mean sigma_xx")),
    (r"osl_rms_residual", _M("1", "OSL rms residual", "OSL fit: rms of sigma_xx - fit over mean sigma_xx")),
    (r"bcc_(?P<part>\w+)", _M("1", "BCC {part}", "constant {part} of the BCC closure fitted to the lattice's stress")),
    (r"osl_(?P<part>\w+)", _M("1", "OSL {part}", "constant {part} of the OSL closure fitted to the lattice's stress")),
    (r"(?P<part>\w+)_fit_A", _M("{unit}", "A of {part}", "A of stderr = A / sqrt(N), fitted to the errors of {part}")),
    (
        r"(?P<part>\w+)_float32_deviation",
        _M("1", "float32 deviation of {part}", "relative deviation of {part}, float32 against float64, same piles"),
    ),
    (
        r"(?P<part>\w+)_float64_se_relative",
        _M("1", "relative s.e. of {part}", "relative standard error of {part} on the float32 comparison's piles"),
    ),
    (
        r"(?P<part>\w+)_tolerance_deviation",
        _M("1", "{part} change", "relative change of {part} against the tightest fixpoint tolerance"),
    ),
    (r"rows_(?P<part>\w+)", _M("{unit}", "{part}", "{part} of piles of this many rows")),
    (r"(?P<part>\w+)_label", _M(None, "{part} text", "the text of each point of {part}, which the file indexes")),
    (r"sweep_(?P<part>\w+)", _M("{key}", "swept {part}", "the values of the swept scene key {part}")),
]


def meaning(name: str) -> Meaning | None:
    """The table's meaning of a variable or coordinate (None: not in the table). NAME_se is NAME's."""
    if name in COORDINATES:
        return COORDINATES[name][0]
    if name in VARIABLES:
        return VARIABLES[name]
    if name.endswith("_se") and (base := meaning(name[:-3])) is not None:
        return Meaning(base.units, f"s.e. of {base.long_name}", f"{base.error} of {name[:-3]}", base.error)
    for pattern, m in FAMILIES:
        if (found := re.fullmatch(pattern, name)) is not None:
            part = found.groupdict().get("part", "")
            units = m.units
            if units == "{unit}":
                units = meaning(part).units if meaning(part) is not None else "1"
            if units == "{key}":  # a swept scene key: an angle in degrees, else a number as the scene gives it
                units = "degree" if part.endswith("_deg") else "1"
            return Meaning(units, m.long_name.format(part=part), m.description.format(part=part), m.error)
    return None


def cf_units(units: str) -> str:
    """The CF `units` of pint's unit `units`: "1" for one made of granwarp's units (UDUNITS does not
    know them; `granwarp_units` holds them), else the unit itself."""
    return "1" if any(t.startswith(GRAIN_UNITS) for t in units.split()) else units


def attributes(name: str, given: dict | None = None) -> dict:
    """A variable's CF attributes, from its row of the table: `units` (CF), `granwarp_units` (pint),
    `long_name` and `description`; attributes `given` beside them are kept, except the units and names
    the table gives (a name not in the table keeps the ones given)."""
    given = dict(given or {})
    m = meaning(name)
    if m is None:
        units = given.pop("units", None)
        return {**({"units": cf_units(units), "granwarp_units": units} if units else {}), **given}
    for key in ("units", "granwarp_units", "long_name", "description"):
        given.pop(key, None)
    if m.units is None:
        return {"long_name": m.long_name, "description": m.description, **given}
    return {
        "units": cf_units(m.units),
        "granwarp_units": m.units,
        "long_name": m.long_name,
        "description": m.description,
        **given,
    }


def axis(name: str) -> str:
    """The CF axis of a dimension's coordinate ("" where it has none)."""
    return COORDINATES.get(name, (None, ""))[1]


def pint_units(name: str, attrs: dict) -> str | None:
    """The unit pint reads for variable `name` with these attributes: its `granwarp_units`; in a file
    written before granwarp_units, the table's unit for the name, else its `units`; a CF bounds
    variable its coordinate's; None for one without units (text)."""
    if "granwarp_units" in attrs:
        return attrs["granwarp_units"]
    if name.endswith("_bounds") and meaning(name[: -len("_bounds")]) is not None:
        return meaning(name[: -len("_bounds")]).units  # CF bounds: their coordinate's unit
    m = meaning(name)
    return m.units if m is not None else attrs.get("units")


# the scales the observables name -> pint's unit
_SCALES = {"W": W, "W per grain": STRESS, "grain diameter": D, "sites": "1", "bonds": "1", "rows": "1"}


def cf_attrs(units: str, long_name: str, **more) -> dict:
    """Attributes of a variable the table does not describe: its unit (pint's name, or one of the
    scales "W", "W per grain", "grain diameter", "sites") and a short name."""
    return {"units": _SCALES.get(units, units), "long_name": long_name, **more}


def define_units(registry=None):
    """Add granwarp's units (UNITS_DEFINITIONS) to a pint registry, cf_xarray's by default, and return
    it; units it already has are left as they are."""
    if registry is None:
        from cf_xarray.units import units as registry
    for line in UNITS_DEFINITIONS.splitlines():
        name = line.split("=")[0].strip()
        if name not in registry:
            registry.define(line)
    return registry


# Every statistic a summary writes without a `<name>_se` beside it, and why it needs none: each is
# exact for the piles of the run (a count, a maximum, a scale fixed before the run, a bin edge, a
# pile's own value), not an estimate of an ensemble mean with a sampling error. A trailing "*" covers
# every name with that prefix. tests/test_per_pile.py checks that every variable a run writes has its
# `_se` or a row here, and docs/outputs.md lists them.
EXACT = {
    "f_linear_bounds": "the edges of the linear bins of f, fixed",
    "f_log_bounds": "the edges of the logarithmic bins of f, fixed",
    "v_scale": "the histogram's unit of V, fixed before the run",
    "v_histogram": "counts of the run's inner sites",
    "tail_samples": "a count of the run's inner sites above tail_from (a straddled bin split by overlap)",
    "floor_balance_max": "the largest floor-balance error over the run's piles (a check: round-off)",
    "residual_max": "the largest fixpoint residual over the run's piles (a check: below the tolerance)",
    "site_balance_max": "the largest site-balance error over the run's piles (a check: round-off)",
    "iterations_max": "the most fixpoint sweep pairs over the run's piles (a cost, not an estimate)",
    "net_*": "a stored pile's own forces",
    "response_bootstrap_groups": "the number of groups the errors over runs resample (a count)",
    "pile_*": "a pile's own value (the per-pile tables: resample them for errors, granwarp.stats.resample)",
}

# statistics of the response file that have no error yet (its noise floors are to give them one)
NO_SE_YET = {
    "response_changed_fraction": "fraction of piles whose response changed",
    "response_fy_spread": "pile-to-pile standard deviation of dV",
    "response_fx_spread": "pile-to-pile standard deviation of dAx",
    "response_balance_max": "the largest response-balance error (a check: round-off; exact)",
    "response_nonlinearity_bias": "the bootstrap's estimate of the nonlinearity's bias from noise",
    "response_peak_height_r2_bias": "the bootstrap's estimate of the R^2's bias from noise",
}


def error_note(name: str) -> str | None:
    """Why variable `name` has no `_se` (EXACT, NO_SE_YET), or None where it should have one."""
    for table in (EXACT, NO_SE_YET):
        if name in table:
            return table[name]
        for key, why in table.items():
            if key.endswith("*") and name.startswith(key[:-1]):
                return why
    return None
