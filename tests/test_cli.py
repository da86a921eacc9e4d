"""The ``suspension`` command line: output shape and the bad-input contract."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from models.errors import UserError
from models.linear import FullCarLinear
from models.params import VehicleParams


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sim.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_modes_json_lists_seven_modes_from_each_engine() -> None:
    result = run_cli("modes", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    reference = FullCarLinear(VehicleParams.paper()).modes()
    for engine in ("linear", "mujoco"):
        assert len(data[engine]) == 7
        for entry, mode in zip(data[engine], reference, strict=True):
            assert entry["label"] == mode.label
            assert entry["freq_hz"] == pytest.approx(mode.freq_hz, rel=5e-3)
            assert entry["damping_ratio"] == pytest.approx(mode.damping_ratio, rel=5e-3)


def test_modes_table_and_vehicle_override(tmp_path) -> None:
    path = tmp_path / "heavy.toml"
    path.write_text("m_body = 1752.0\n")  # twice the body mass: body modes drop ~1/sqrt(2)
    result = run_cli("modes", "--vehicle", str(path))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 8 and "linear" in lines[0] and "MuJoCo" in lines[0]
    heavy = FullCarLinear(VehicleParams.from_toml(path)).modes()
    assert f"{heavy[0].freq_hz:.4f}" in lines[1]


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (None, "not found"),
        ("m_body = [", "not valid TOML"),
        ("wheelbase = 3.0", "wheelbase: unknown key"),
        ("m_body = -876.0", "m_body: input should be greater than or equal to 10"),
        ("m_body = 1e308", "m_body: input should be less than or equal to 100000"),
        ("m_body = 1e-300", "m_body: input should be greater than or equal to 10"),
        ("k_tyre = 1e300", "k_tyre: input should be less than or equal to"),
        ("m_wheel_front = 1e-9", "m_wheel_front: input should be greater than or equal to 1"),
        ("gravity = 1e12", "gravity: input should be less than or equal to 30"),
        ("[vehicle]\nm_body = 900.0\n[other]\nx = 1", "[other]: unknown table"),
    ],
    ids=[
        "missing",
        "bad_toml",
        "unknown_key",
        "negative_mass",
        "huge_mass",
        "tiny_mass",
        "stiff_tyre",
        "feather_wheel",
        "gravity",
        "stray_table",
    ],
)
def test_bad_vehicle_file_gives_one_line_and_exit_2(tmp_path, content, fragment) -> None:
    path = tmp_path / "vehicle.toml"
    if content is not None:
        path.write_text(content)
    result = run_cli("modes", "--vehicle", str(path))
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert fragment in lines[0] and "Traceback" not in result.stderr


def test_a_bug_is_a_traceback_not_a_usage_error(monkeypatch) -> None:
    """Issue 10: only a UserError is exit 2; any other ValueError is a bug and propagates."""
    from sim import cli

    def broken(args):
        raise ValueError("an internal bug")

    monkeypatch.setattr(cli, "_cmd_modes", broken)
    with pytest.raises(ValueError, match="an internal bug"):
        cli.main(["modes"])

    def refused(args):
        raise UserError("vehicle file 'x.toml': m_body: bad")

    monkeypatch.setattr(cli, "_cmd_modes", refused)
    assert cli.main(["modes"]) == 2
