"""VehicleParams: the paper's values, validation and TOML loading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.conventions import CORNERS
from models.errors import UserError
from models.params import VehicleParams


def test_paper_values_are_table_2() -> None:
    p = VehicleParams.paper()
    assert (p.m_body, p.i_roll, p.i_pitch) == (876.0, 438.0, 2337.0)
    assert (p.m_wheel_front, p.m_wheel_rear) == (153.0, 85.0)
    assert (p.a, p.b, p.track_front, p.track_rear) == (0.945, 1.718, 1.512, 1.47)
    assert (p.k_front, p.k_rear, p.k_tyre) == (12480.0, 15730.0, 240e3)
    assert (p.c_front, p.c_rear) == (348.0, 782.0)


def test_corner_views_follow_corner_order(params: VehicleParams) -> None:
    assert CORNERS == ("FL", "RL", "FR", "RR")
    np.testing.assert_array_equal(params.wheel_mass, [153, 85, 153, 85])
    np.testing.assert_array_equal(params.k_susp, [12480, 15730, 12480, 15730])
    np.testing.assert_array_equal(params.c_susp, [348, 782, 348, 782])
    # Half tracks, left positive; pitch arms front -a, rear +b (docs/paper.md).
    np.testing.assert_allclose(params.corner_y, [0.756, 0.735, -0.756, -0.735])
    np.testing.assert_allclose(params.corner_p, [-0.945, 1.718, -0.945, 1.718])
    assert math.isclose(params.rear_delay(20.0), 2.663 / 20.0)


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("m_body", -876.0, "greater than or equal to 10"),
        ("m_wheel_rear", 0.0, "greater than or equal to 1"),
        ("i_pitch", math.nan, "finite number"),
        ("k_tyre", math.inf, "finite number"),
        ("c_front", -1.0, "greater than or equal to 0"),
        ("a", "far", "valid number"),
        ("a", True, "valid number"),
    ],
)
def test_invalid_values_name_the_field(field: str, value: object, fragment: str) -> None:
    with pytest.raises(UserError, match=rf"^vehicle: {field}: .*{fragment}"):
        VehicleParams(**{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("m_body", 1e308),
        ("m_body", 1e-300),
        ("k_tyre", 1e300),
        ("m_wheel_front", 1e-9),
        ("gravity", 1e12),
    ],
)
def test_absurd_finite_values_are_refused_in_one_line(tmp_path, field: str, value: float) -> None:
    """Issue 9 item 2: finite but absurd values were accepted (or a ZeroDivisionError)."""
    path = tmp_path / "car.toml"
    path.write_text(f"{field} = {value!r}\n")
    with pytest.raises(UserError) as info:
        VehicleParams.from_toml(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"vehicle file {str(path)!r}: {field}: input should be")
    with pytest.raises(UserError, match=rf"^vehicle: {field}: "):
        VehicleParams.paper().replace(**{field: value})


def test_every_field_has_a_documented_range() -> None:
    """Each field's range is declared, lies around the paper's value, and is in the docstring."""
    ranges = VehicleParams.ranges()
    assert set(ranges) == set(VehicleParams.field_names())
    doc = " ".join((VehicleParams.__doc__ or "").split())
    for name in VehicleParams.field_names():
        assert f"{name}:" in doc, name
    # The ranges reach from a small car to a loaded truck (a 40 t sprung mass,
    # a 1e6 N/m truck tyre, 1500 kg axles per side) without accepting nonsense.
    truck = VehicleParams(m_body=40_000.0, k_tyre=1e6, m_wheel_front=1500.0, k_front=1e6,
                          k_rear=1e6)  # fmt: skip
    assert truck.m_body == 40_000.0
    small = VehicleParams(m_body=300.0, m_wheel_front=8.0, m_wheel_rear=8.0, k_tyre=1e5)
    assert small.m_wheel_front == 8.0


def test_zero_damping_is_allowed() -> None:
    assert VehicleParams(c_front=0.0, c_rear=0.0).c_front == 0.0


def test_toml_subset_overrides_the_paper(tmp_path) -> None:
    path = tmp_path / "car.toml"
    path.write_text("m_body = 1000\nk_front = 2e4\n")
    p = VehicleParams.from_toml(path)
    assert (p.m_body, p.k_front, p.k_rear) == (1000.0, 20000.0, 15730.0)
    (tmp_path / "table.toml").write_text("[vehicle]\nm_body = 900.0\n")
    assert VehicleParams.from_toml(tmp_path / "table.toml").m_body == 900.0
    # A byte-order mark (a Windows editor's) is not part of the TOML.
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbfm_body = 1000\n")
    assert VehicleParams.from_toml(tmp_path / "bom.toml").m_body == 1000.0


def test_an_empty_path_is_named_as_empty() -> None:
    """Path("") is the current folder: the message said "'.' is a directory"."""
    with pytest.raises(UserError, match="the vehicle file path is empty"):
        VehicleParams.from_toml("")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("mass = 3\n", "mass: unknown key"),
        ("m_body = -3\n", "m_body: input should be greater than or equal to 10"),
        ("m_body = [\n", "not valid TOML"),
        ("m_body = true\n", "m_body: input should be a valid number"),
    ],
)
def test_bad_toml_is_refused_with_the_file_named(tmp_path, text: str, fragment: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=fragment) as info:
        VehicleParams.from_toml(path)
    assert "bad.toml" in str(info.value)


def test_missing_file_is_named(tmp_path) -> None:
    with pytest.raises(ValueError, match="not found"):
        VehicleParams.from_toml(tmp_path / "absent.toml")


def test_stray_table_in_a_vehicle_file_is_named(tmp_path) -> None:
    """Issue 9 item 12: a stray [other] table said "unknown vehicle parameter 'vehicle'"."""
    path = tmp_path / "car.toml"
    path.write_text("[vehicle]\nm_body = 900.0\n\n[other]\nx = 1\n")
    with pytest.raises(UserError) as info:
        VehicleParams.from_toml(path)
    message = str(info.value)
    assert message.startswith(f"vehicle file {str(path)!r}: [other]: unknown table")
    assert "'vehicle'" not in message
    (tmp_path / "flat.toml").write_text("m_body = 900.0\n[other]\nx = 1\n")
    with pytest.raises(UserError, match=r"flat.toml': \[other\]: unknown table"):
        VehicleParams.from_toml(tmp_path / "flat.toml")


def test_frozen(params: VehicleParams) -> None:
    with pytest.raises((AttributeError, ValueError)):
        params.m_body = 1.0  # type: ignore[misc]


def test_a_body_the_springs_cannot_hold_is_refused() -> None:
    """A mass slip (8760 for 876 kg) or car springs under a truck body would sit the body
    metres down on its springs; the check's static deflection is the linear model's."""
    from models.linear import FullCarLinear
    from models.params import MAX_STATIC_SPRING_DEFLECTION

    paper = VehicleParams.paper()
    spring_load, _ = FullCarLinear(paper).static_loads()
    static = spring_load / paper.k_susp  # 0.22 m front, 0.10 m rear
    assert static.max() < MAX_STATIC_SPRING_DEFLECTION
    # Within 1e-9 of the limit the linear model's own static solution puts: accepted
    # below it, refused above it (the check's closed form is that solution).
    limit = paper.m_body * MAX_STATIC_SPRING_DEFLECTION / static.max()
    VehicleParams(m_body=limit * (1 - 1e-9))
    with pytest.raises(UserError, match="the springs would be compressed 1 m"):
        VehicleParams(m_body=limit * (1 + 1e-9))
    with pytest.raises(UserError, match=r"^vehicle: the springs would be compressed 2.22 m"):
        VehicleParams(m_body=8760.0)
    with pytest.raises(UserError, match="check m_body against k_front and k_rear"):
        VehicleParams(m_body=40_000.0, k_front=1e6)  # car springs at the rear


def test_inertias_no_rigid_body_has_are_refused() -> None:
    """A race car's roll and pitch with the default yaw (the audit's 80 + 250 < 2500)
    was a 26-line MuJoCo traceback ("inertia must satisfy A + B >= C")."""
    with pytest.raises(UserError, match=r"^vehicle: i_roll 80, i_pitch 250 and i_yaw 2500"):
        VehicleParams(i_roll=80.0, i_pitch=250.0)
    VehicleParams(i_roll=80.0, i_pitch=250.0, i_yaw=300.0)  # a body's: accepted
