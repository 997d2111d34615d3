"""The component inertia model (sysid.inertia): the thesis' components, the body formulas, the
parallel-axis theorem, and the checks of a components file."""

from __future__ import annotations

import numpy as np
import pytest

from sim.errors import ConfigError
from sysid.inertia import bundled_components, compute, load_components, parse_components


@pytest.fixture(scope="module")
def thesis():
    return compute(load_components(bundled_components("thesis")))


def one(**component):
    return compute(parse_components({"components": [component]}))


def test_the_thesis_components_reproduce_ixx_and_iyy_0_054098(thesis):
    assert thesis.diagonal[0] == pytest.approx(0.054098, abs=5e-7)
    assert thesis.diagonal[1] == pytest.approx(0.054098, abs=5e-7)


def test_the_thesis_components_give_izz_0_105621_and_the_thesis_mass_2_545_kg(thesis):
    assert thesis.diagonal[2] == pytest.approx(0.105621, abs=5e-7)
    assert thesis.mass_kg == pytest.approx(2.545)
    np.testing.assert_allclose(thesis.centre_of_mass_m, 0.0, atol=1e-15)


def test_the_thesis_izz_excess_is_the_out_of_plane_term_its_own_ixx_and_iyy_leave_no_room_for(thesis):
    ref = np.array(thesis.model.reference_inertia_kgm2)
    # Ixx + Iyy − Izz = 2∫z²dm: only the pad's length (M l²/6) here, whatever the point masses' places
    assert thesis.out_of_plane() == pytest.approx([1.545 * 0.10 ** 2 / 6, 0.0, 0.0], abs=1e-12)
    excess = thesis.diagonal[2] - ref[2]
    assert excess == pytest.approx((ref[0] + ref[1] - ref[2]) - thesis.out_of_plane().sum(), abs=1e-6)
    assert excess == pytest.approx(0.001584, abs=1e-6)


def test_each_thesis_component_has_its_eq_5_8_to_5_10_part_and_the_shares_sum_to_one(thesis):
    pad, motors, corners = (np.diag(p) for p in thesis.parts_kgm2)
    assert pad == pytest.approx([1.545 * (0.085 ** 2 / 4 + 0.10 ** 2 / 12)] * 2 + [1.545 * 0.085 ** 2 / 2])
    assert motors == pytest.approx([4 * 0.130 * 0.17 ** 2] * 2 + [4 * 0.130 * 2 * 0.17 ** 2])
    assert corners == pytest.approx([4 * 0.120 * 0.27 ** 2] * 2 + [4 * 0.120 * 2 * 0.27 ** 2])
    np.testing.assert_allclose(thesis.shares().sum(axis=0), 1.0)
    assert np.count_nonzero(thesis.tensor_kgm2 - np.diag(thesis.diagonal)) == 0


def test_a_cylinder_along_x_has_its_axial_inertia_about_x():
    along_z = one(kind="cylinder", mass_kg=2.0, radius_m=0.1, length_m=0.3).diagonal
    along_x = one(kind="cylinder", mass_kg=2.0, radius_m=0.1, length_m=0.3, axis="x").diagonal
    assert along_z == pytest.approx([2 * (0.01 / 4 + 0.09 / 12)] * 2 + [2 * 0.01 / 2])
    assert along_x == pytest.approx(along_z[[2, 0, 1]])


def test_a_tube_adds_the_inner_radius_squared_to_the_outer_one():
    tube = one(kind="cylinder", mass_kg=1.0, radius_m=0.1, inner_radius_m=0.08, length_m=0.2).diagonal
    assert tube == pytest.approx([(0.01 + 0.0064) / 4 + 0.04 / 12] * 2 + [(0.01 + 0.0064) / 2])


def test_a_box_and_a_thin_rod_have_their_textbook_inertias():
    box = one(kind="box", mass_kg=12.0, size_m=[1.0, 2.0, 3.0]).diagonal
    assert box == pytest.approx([13.0, 10.0, 5.0])
    rod = one(kind="rod", mass_kg=12.0, length_m=2.0, axis="y").diagonal
    assert rod == pytest.approx([4.0, 0.0, 4.0])


def test_masses_off_the_origin_are_taken_about_their_common_centre_of_mass():
    result = compute(parse_components({"components": [
        {"kind": "point", "mass_kg": 1.0, "position_m": [1.0, 0.0, 0.0]},
        {"kind": "point", "mass_kg": 3.0, "position_m": [-1.0, 0.0, 0.0]}]}))
    assert result.centre_of_mass_m == pytest.approx([-0.5, 0.0, 0.0])
    assert result.diagonal == pytest.approx([0.0, 3.0, 3.0])   # 1·1.5² + 3·0.5²


def test_an_asymmetric_layout_reports_its_products_of_inertia():
    result = compute(parse_components({"components": [
        {"kind": "point", "mass_kg": 1.0, "positions_m": [[1.0, 1.0, 0.0], [-1.0, -1.0, 0.0]]}]}))
    assert result.tensor_kgm2[0, 1] == pytest.approx(-2.0)
    assert result.to_dict()["products_of_inertia_kgm2"]["xy"] == pytest.approx(-2.0)


@pytest.mark.parametrize("component, key", [
    ({"kind": "sphere", "mass_kg": 1.0}, "components[0].kind"),
    ({"kind": "point", "mass_kg": -1.0}, "components[0].mass_kg"),
    ({"kind": "cylinder", "mass_kg": 1.0, "radius_m": 0.1}, "components[0].length_m"),
    ({"kind": "cylinder", "mass_kg": 1.0, "radius_m": 0.1, "length_m": 0.1, "axis": "w"},
     "components[0].axis"),
    ({"kind": "point", "mass_kg": 1.0, "position_m": [0, 0]}, "components[0].position_m"),
    ({"kind": "point", "mass_kg": 1.0, "radius_m": 0.1}, "components[0].radius_m"),
    ({"kind": "rod", "mass_kg": 1.0, "length_m": 1.0}, "components[0].axis"),
])
def test_a_bad_component_fails_naming_the_file_and_the_key(tmp_path, component, key):
    import yaml
    path = tmp_path / "parts.yaml"
    path.write_text(yaml.safe_dump({"components": [component]}))
    with pytest.raises(ConfigError) as info:
        load_components(path)
    assert str(info.value).startswith(f"{path}: {key}")
