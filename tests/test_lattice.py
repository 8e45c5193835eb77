import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from allocator import build_homes, load_positioner
from allocator.lattice import dither_offsets_mm


def test_lattice_density_and_spacing():
    pos = load_positioner("desi-echidna")
    homes = build_homes(pos, 3.0, 1, np.random.default_rng(0))
    # hexagonal density 2 / (sqrt(3) p^2) over the 780 mm square: ~6500 (the paper: 6525)
    expected = homes.field_mm**2 * 2 / (np.sqrt(3) * pos.pitch_mm**2)
    assert abs(homes.n_spines - expected) / expected < 0.02
    d, _ = cKDTree(homes.base_xy_mm).query(homes.base_xy_mm, k=7)
    assert np.allclose(d[:, 1], pos.pitch_mm)
    inner = np.all(np.abs(homes.base_xy_mm) < 0.5 * homes.field_mm - pos.pitch_mm, axis=1)
    assert np.allclose(d[inner, 1:7], pos.pitch_mm)  # six neighbours at one pitch


def test_dither_spreads_passes_over_one_cell():
    off = dither_offsets_mm("r2", 5, 10.4)
    assert np.allclose(off[0], 0)
    # distinct offsets, all within one primitive cell of the origin
    assert len({tuple(np.round(o, 6)) for o in off}) == 5
    assert np.all(np.linalg.norm(off, axis=1) < 10.4)
    assert np.allclose(dither_offsets_mm("none", 3, 10.4), 0)


def _hr(layout):
    pos = dataclasses.replace(load_positioner("4most-echidna"), type_layout=layout)
    homes = build_homes(pos, 1.5, 1, np.random.default_rng(0))
    hr = homes.spine_type == homes.type_names.index("HR")
    pairs = cKDTree(homes.base_xy_mm).query_pairs(pos.pitch_mm * 1.01, output_type="ndarray")
    return hr, hr[pairs[:, 0]] & hr[pairs[:, 1]], pos, homes


def test_sublattice_types_are_two_to_one_and_never_adjacent():
    hr, both, _, _ = _hr("sublattice")
    assert abs(hr.mean() - 1 / 3) < 0.02
    assert not np.any(both)


def test_stripes_are_lines_three_rows_apart():
    hr, both, pos, homes = _hr("stripes")
    assert abs(hr.mean() - 1 / 3) < 0.02
    # every HR spine has exactly two HR neighbours (its line), and lines lie 3 rows apart
    d = cKDTree(homes.base_xy_mm[hr]).query(homes.base_xy_mm[hr], k=3)[0]
    inner = np.all(np.abs(homes.base_xy_mm[hr]) < 0.5 * homes.field_mm - 2 * pos.pitch_mm, axis=1)
    assert np.allclose(d[inner, 1:3], pos.pitch_mm)
    assert np.any(both)


def test_disabled_spines_are_marked():
    pos = load_positioner("desi-echidna")
    homes = build_homes(pos, 0.5, 2, np.random.default_rng(0), disabled=[0, 5])
    assert homes.disabled.sum() == 2 and homes.disabled[0] and homes.disabled[5]
