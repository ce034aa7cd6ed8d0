"""Force chains as strands (granwarp/io/chain_strands.py): hand-made bond lists and a real pile."""

import numpy as np
import pytest

import granwarp as gw
from granwarp.io.chain_strands import StrandBuilder, sites_text, strand_fields, strands

from reference import strong_bonds


def bonds(*chain):
    """(row, k, to_k, force) columns of bonds given as (row, k, to_k, force) tuples."""
    return [list(c) for c in zip(*chain)]


def test_a_straight_chain_is_one_strand_top_down():
    b = bonds((2, 2, 3, 5.0), (0, 0, 1, 5.0), (1, 1, 2, 6.0), (3, 3, 4, 4.0))  # any order in
    assert strands(*b) == [[1, 2, 0, 3]]


@pytest.mark.parametrize("left, right, goes_on", [(3.0, 4.0, 2), (4.0, 3.0, 1)])
def test_at_a_fork_the_stronger_bond_carries_the_strand_on(left, right, goes_on):
    # (0, 0) -> (1, 1), then (1, 1) forks to (2, 0) and (2, 2)
    b = bonds((0, 0, 1, 5.0), (1, 1, 0, left), (1, 1, 2, right))
    other = 3 - goes_on
    assert strands(*b) == [[0, goes_on], [other]]


@pytest.mark.parametrize("left, right", [(3.0, 4.0), (4.0, 3.0)])
def test_at_a_merge_the_stronger_strand_goes_on_and_the_other_ends(left, right):
    # (0, -1) -> (1, 0) and (0, 1) -> (1, 0) meet at (1, 0); one bond below it
    b = bonds((0, -1, 0, left), (0, 1, 0, right), (1, 0, 1, 9.0))
    stronger = 0 if left > right else 1
    assert strands(*b) == ([[0, 2], [1]] if stronger == 0 else [[0], [1, 2]])


def test_two_crossing_chains_stay_two_strands_strongest_to_strongest():
    # A runs down-right (0,-1) (1,0) (2,1) (3,2); B down-left (0,1) (1,0) (2,-1) (3,-2); they cross at (1, 0)
    a = [(0, -1, 0, 8.0), (1, 0, 1, 9.0), (2, 1, 2, 8.0)]
    c = [(0, 1, 0, 5.0), (1, 0, -1, 6.0), (2, -1, -2, 5.0)]
    got = strands(*bonds(*a, *c))
    assert sorted(got) == [[0, 1, 2], [3, 4, 5]]
    # where the weaker arrival leaves by the stronger bond, the strongest arrival takes it: the strands bend
    c[1] = (1, 0, -1, 10.0)
    got = strands(*bonds(*a, *c))
    assert sorted(got) == [[0, 4, 5], [3, 1, 2]]


def test_a_gap_or_a_sidestep_ends_a_strand():
    # rows 0, 1 then nothing in row 2: the bond of row 3 at the same site starts a new strand
    assert strands(*bonds((0, 0, 1, 5.0), (1, 1, 2, 5.0), (3, 2, 3, 5.0))) == [[0, 1], [2]]
    # the chain lands at (1, 1) but row 1's strong bond leaves from (1, 3)
    assert strands(*bonds((0, 0, 1, 5.0), (1, 3, 4, 5.0))) == [[0], [1]]


def test_ties_go_to_the_left_and_strands_are_numbered_as_they_start():
    # a fork with equal forces: the bond to the left carries the strand on
    assert strands(*bonds((0, 0, 1, 5.0), (1, 1, 2, 3.0), (1, 1, 0, 3.0))) == [[0, 2], [1]]
    # a merge with equal forces: the strand from the left goes on
    assert strands(*bonds((0, 1, 0, 3.0), (0, -1, 0, 3.0), (1, 0, 1, 9.0))) == [[1, 2], [0]]
    # a grain with two bonds below and none arriving: two strands, the left one first
    assert strands(*bonds((4, 0, 1, 9.0), (4, 0, -1, 1.0))) == [[1], [0]]


def test_bad_bonds_are_refused():
    with pytest.raises(ValueError, match="top-down: row 2 after row 3"):
        b = StrandBuilder()
        b.add([3], [0], [1], [1.0])
        b.add([2], [0], [1], [1.0])
    with pytest.raises(ValueError, match="to_k = k -/\\+ 1"):
        strands([0], [0], [2], [1.0])
    with pytest.raises(ValueError, match="given twice"):
        strands([0, 0], [0, 0], [1, 1], [1.0, 2.0])
    with pytest.raises(ValueError, match="one value per bond"):
        strands([0, 1], [0], [1], [1.0])


def test_sites_text_lists_short_strands_and_cuts_long_ones():
    assert sites_text([5, 6], [0, 1], 2) == "(5, 0) -> (6, 0.5) -> (7, 1)"
    text = sites_text(list(range(20)), list(range(20)), 20)
    assert text.startswith("(0, 0) -> (1, 0.5) -> ") and text.endswith("-> ... -> (20, 10) (21 sites)")
    assert text.count("->") == 11  # ten sites, the cut, the last site
    twelve = sites_text(list(range(11)), list(range(11)), 11)
    assert "..." not in twelve and twelve.endswith("-> (10, 5) -> (11, 5.5)")  # 12 sites: all of them


@pytest.fixture(scope="module")
def pile():
    scene = gw.parse_scene('name = "s"\nrows = 150\nseed = 5\n[observables]\nchain_factor = 2.0\n')
    res = gw.simulate(scene, networks=1)
    b = strong_bonds(res.networks[0], scene.option("chain_factor"))
    row, k, to_k = (b[:, i].astype(int) for i in range(3))
    return row, k, to_k, b[:, 3], b[:, 4]


def test_a_real_piles_strands_cover_its_strong_bonds_once_and_cannot_be_joined(pile):
    row, k, to_k, force, rel = pile
    paths = strands(row, k, to_k, force)
    assert len(row) > 200 and 1 < len(paths) < len(row)
    assert sorted(i for p in paths for i in p) == list(range(len(row)))  # each strong bond in exactly one
    for p in paths:
        assert np.all(row[p][1:] == row[p][:-1] + 1) and np.all(k[p][1:] == to_k[p][:-1])  # consecutive share a grain
    ends = {(row[p[-1]] + 1, to_k[p[-1]]) for p in paths}
    starts = {(row[p[0]], k[p[0]]) for p in paths}
    assert not ends & starts  # no strand ends where another starts: none can be joined to another
    # the fewest paths: at each grain, the bonds leaving it beyond those arriving start strands
    grains = {}
    for r, a, b in zip(row, k, to_k):
        grains.setdefault((r, a), [0, 0])[1] += 1
        grains.setdefault((r + 1, b), [0, 0])[0] += 1
    assert len(paths) == sum(max(0, out - arrive) for arrive, out in grains.values())
    assert max(len(p) for p in paths) >= 5  # the pile has chains, not only single bonds
    # a pure function of the bonds: the same strands from shuffled input, and row by row
    perm = np.random.default_rng(0).permutation(len(row))
    shuffled = strands(row[perm], k[perm], to_k[perm], force[perm])
    assert [perm[p].tolist() for p in shuffled] == paths
    b = StrandBuilder()
    for r in np.unique(row):
        on = row == r
        b.add(row[on], k[on], to_k[on], force[on])
    assert b.paths == paths


def test_strand_fields_are_the_strands_own_bonds(pile):
    row, k, to_k, force, rel = pile
    paths = strands(row, k, to_k, force)
    f = strand_fields(paths, row, k, to_k, force, rel)
    assert len(f["force"]) == len(f["sites"]) == len(paths)
    assert all(len(v) == 0 for v in strand_fields([], row, k, to_k, force, rel).values())
    for j, p in enumerate(paths):
        assert f["force"][j] == force[p].max() and f["mean_force"][j] == pytest.approx(force[p].mean(), rel=1e-14)
        assert f["force_over_row_mean"][j] == pytest.approx(rel[p].max(), rel=1e-6)
        assert f["rows"][j] == f"{row[p[0]]}..{row[p[-1]]}" and f["bonds"][j] == len(p)
        assert f["sites"][j].startswith(f"({row[p[0]]}, {k[p[0]] / 2:g}) -> ")
