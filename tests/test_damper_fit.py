"""Fitting damper models to rig data (issue 14): the fits, the rig, the CSV, the device file.

Independent checks: forces of a fitted model against the *noise-free* forces
of the device that made the data, on records not used for fitting; the fit's
Bouc-Wen integrator against the stiff LSODA integration of
``SpencerBoucWen.simulate``; the velocity estimate against the exact
derivative.
"""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from models import damper_fit as df
from models.device import device_from_mapping, device_toml, load_device, resolve_device
from models.errors import UserError
from models.mr_damper import MRDamperParams, SpencerParams
from sim.cli import main
from sim.fit_damper import read_records
from sim.rig import DEFAULT_LEVELS, default_levels, rig_records

NOISE = 0.02  # the 2 % sensor noise (of each record's RMS force)
# A smaller rig than the default for test speed: the Bouc-Wen fit's cost grows
# with the longest record (0.67 s here) and the iterations.
BW_RIG = {"frequencies": (3.0, 5.0), "amplitudes": (0.005, 0.01), "levels": (0.0, 1.0, 2.25)}
# Validation: other frequencies and amplitudes, levels between the fitted ones.
BW_VAL = {"frequencies": (4.0,), "amplitudes": (0.0075,), "levels": (0.5, 1.5)}


def rel_rms(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    a, b = np.concatenate(a), np.concatenate(b)
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


@functools.cache
def bouc_wen_fit() -> tuple[df.FitResult, list[df.Record]]:
    records, _ = rig_records(SpencerParams.published(), noise=NOISE, seed=1, **BW_RIG)
    return df.fit_bouc_wen(records), records


# --- velocity -------------------------------------------------------------------------------


def test_savitzky_golay_velocity_error() -> None:
    # 5 Hz, 10 mm at 2 kHz: the cubic SG derivative over 10 ms errs by
    # ~(w T)^4 / 1000 ~ 1e-5 of the peak rate noise-free; with 5 um of
    # displacement noise it stays below 1 % of the peak rate while a plain
    # central difference (noise / dt ~ 7 mm/s) is several times worse.
    w, amp = 2 * math.pi * 5.0, 0.01
    t = np.arange(2001) / 2000.0
    x, v = amp * np.sin(w * t), amp * w * np.cos(w * t)
    peak = amp * w
    assert np.max(np.abs(df.differentiate(t, x) - v)) < 1e-4 * peak
    noisy = x + 5e-6 * np.random.default_rng(0).standard_normal(len(t))
    sg = np.sqrt(np.mean((df.differentiate(t, noisy) - v) ** 2))
    central = np.sqrt(np.mean((np.gradient(noisy, t) - v) ** 2))
    assert sg < 0.01 * peak
    assert central > 3 * sg


def test_uneven_sampling_uses_second_order_differences() -> None:
    # Jittered times: np.gradient's second-order differences, error ~ (w dt)^2 / 6.
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.4e-3, 0.6e-3, 2000))
    w = 2 * math.pi * 5.0
    v = df.differentiate(t, 0.01 * np.sin(w * t))
    assert np.max(np.abs(v - 0.01 * w * np.cos(w * t))) < 1e-3 * 0.01 * w


# --- forward models -------------------------------------------------------------------------


def test_fit_integrator_against_lsoda() -> None:
    # The rig simulates with LSODA (rtol 1e-7); the fit's fixed-step
    # Rosenbrock-Euler, first order, measured 2.1e-3 of the RMS force at
    # 2e-4 s and 6.4e-4 at 1e-4 s over the default rig; bars 1.5x those.
    params = SpencerParams.published()
    records, clean = rig_records(params)
    err_coarse = rel_rms(df.bouc_wen_record_forces(params, records, h=2e-4), clean)
    err_fine = rel_rms(df.bouc_wen_record_forces(params, records, h=1e-4), clean)
    assert err_coarse < 3.2e-3
    assert err_fine < 1e-3
    assert err_fine < 0.5 * err_coarse  # first order: halving h halves the error or better


def test_batched_parameter_sets_are_independent() -> None:
    # One call simulates many sets: each column equals that set simulated alone.
    records, _ = rig_records(SpencerParams.published(), frequencies=(5.0,), amplitudes=(0.01,))
    grid = df._grid(records, df.BOUC_WEN_STEP)
    theta = df.spencer_theta(SpencerParams.published())
    sets = np.vstack([theta, theta * 1.1, theta * 0.9])
    together = df._bouc_wen_samples(sets, grid, A=301.0, n=2.0)
    for j in range(3):
        alone = df._bouc_wen_samples(sets[j : j + 1], grid, A=301.0, n=2.0)[:, 0]
        np.testing.assert_array_equal(together[:, j], alone)


# --- the rig --------------------------------------------------------------------------------


def test_rig_is_seeded_and_noise_has_its_size() -> None:
    a, clean = rig_records(MRDamperParams(), noise=NOISE, seed=3)
    b, _ = rig_records(MRDamperParams(), noise=NOISE, seed=3)
    c, _ = rig_records(MRDamperParams(), noise=NOISE, seed=4)
    np.testing.assert_array_equal(np.concatenate([r.force for r in a]),
                                  np.concatenate([r.force for r in b]))  # fmt: skip
    assert not np.array_equal(a[0].force, c[0].force)
    # 39460 samples: the sample RMS of the noise is within ~1 % of 2 %
    assert rel_rms([r.force for r in a], clean) == pytest.approx(NOISE, rel=0.03)


def test_rig_default_levels_span_the_device_input_range() -> None:
    quick = {"frequencies": (5.0,), "amplitudes": (0.01,), "cycles": 1.0}
    levels = [r.level for r in rig_records(MRDamperParams(), **quick)[0]]
    assert tuple(levels) == DEFAULT_LEVELS["algebraic"]  # the project's device: unchanged
    # A 1 A device was tested at up to 2 A, beyond its coil; now evenly to its i_max
    levels = [r.level for r in rig_records(MRDamperParams(i_max=1.0), **quick)[0]]
    assert levels == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert default_levels("bouc-wen", 2.25) == DEFAULT_LEVELS["bouc-wen"]


def rig_refusal(tmp_path, capsys, *args: str) -> str:
    """``suspension rig --out r.csv ARGS`` in this process: its one stderr line, having
    checked exit status 2 and that no file was written."""
    out = tmp_path / "r.csv"
    try:
        code = main(["rig", "--out", str(out), *args])
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists()
    return err


RIG_REFUSALS = {
    "seed": (("--seed", "-1"), "--seed must be a whole number >= 0, got -1"),
    "cycles": (("--cycles", "1e308"), "would take inf samples, more than 20,000,000"),
    "rate": (("--rate", "1e308"), "would take inf samples, more than 20,000,000"),
    "noise": (("--noise", "nan"), "--noise must be a finite number >= 0"),
    "displacement_noise": (
        ("--displacement-noise=-1e-3",),
        "--displacement-noise must be a finite number >= 0",
    ),
    # metres of stroke: 1e308 m made NaN forces and infinite rates, 10 (mm?) ran
    "amplitude_huge": (("--amplitudes", "1e308"), "--amplitudes 1e+308 m is above 0.5 m"),
    "amplitude_mm": (("--amplitudes", "10"), "(amplitudes are in m: 10 mm is 0.01)"),
    "frequency": (
        ("--frequencies", "2,500", "--rate", "5000"),
        "--frequencies 500 Hz is above 100 Hz",
    ),
    "peak_rate": (
        ("--amplitudes", "0.4", "--frequencies", "50", "--rate", "5000"),
        "a peak rate of 126 m/s, above the 10 m/s",
    ),
    "force_inf": (("--noise", "1e308"), "not a finite number"),
    "displacement_inf": (("--displacement-noise", "1e308"), "not a finite number"),
    # currents in A, from 0 to the device's i_max (2 A), Spencer's voltages to u_max 2.25 V
    "level_ma": (("--levels", "0,200"), "--levels 200 is outside 0 to 2, the device's input"),
    "level_negative": (("--levels=-1,1",), "--levels -1 is outside 0 to 2"),
    "level_nan": (("--levels", "0,nan"), "--levels nan is outside 0 to 2"),
    "voltage_high": (("--model", "bouc-wen", "--levels", "0,3"), "--levels 3 is outside 0 to 2.25"),
    # '' ran the defaults, '1,,2' dropped the gap, '2,2' made every test twice
    "list_empty": (("--frequencies", ""), "argument --frequencies: an empty list"),
    "list_gap": (("--amplitudes", "0.005,,0.01"), "argument --amplitudes: an empty entry in"),
    "list_end": (("--levels", "0,1,"), "argument --levels: an empty entry in '0,1,'"),
    "frequency_twice": (("--frequencies", "2,2"), "--frequencies gives 2 twice"),
    "amplitude_twice": (("--amplitudes", "0.01,0.005,0.01"), "--amplitudes gives 0.01 twice"),
    "level_twice": (("--levels", "0,1,1.0"), "--levels gives 1 twice"),
}


@pytest.mark.parametrize(("args", "fragment"), RIG_REFUSALS.values(), ids=RIG_REFUSALS.keys())
def test_bad_rig_flags_are_one_line_exit_2(tmp_path, capsys, args, fragment) -> None:
    err = rig_refusal(tmp_path, capsys, *args)
    assert fragment in err, err


def test_rig_does_not_replace_an_existing_file_without_force(tmp_path, capsys) -> None:
    out = tmp_path / "measured.csv"
    measured = "time,displacement,force,current\n0,0,0,1\n"  # could be real rig data
    out.write_text(measured)
    quick = ["--frequencies", "5", "--amplitudes", "0.01", "--levels", "0,1", "--cycles", "1"]
    assert main(["rig", "--out", str(out), *quick]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "--force to replace it" in err, err
    assert out.read_text() == measured
    assert main(["rig", "--out", str(out), *quick, "--force"]) == 0
    assert out.read_text().startswith("record,time,displacement,velocity,force,current\n")


def test_rig_levels_stop_at_a_device_file_limit(tmp_path, capsys) -> None:
    device = tmp_path / "d.toml"
    device.write_text(device_toml(MRDamperParams(i_max=1.0), input_name="current"))
    err = rig_refusal(tmp_path, capsys, "--device", str(device), "--levels", "0,1.5")
    assert "--levels 1.5 is outside 0 to 1, the device's input range (i_max" in err


# --- the fits -------------------------------------------------------------------------------


def test_algebraic_fit_recovers_forces_within_the_noise() -> None:
    truth = MRDamperParams()
    records, _ = rig_records(truth, noise=NOISE, seed=1)
    val, val_clean = rig_records(truth, frequencies=(2.5, 4.5), amplitudes=(0.0075,),
                                 levels=(0.25, 1.25, 1.75), noise=NOISE, seed=2)  # fmt: skip
    result = df.fit_algebraic(records)
    # the residual is the noise itself (sample RMS within a few % of 2 %) ...
    assert result.rms_rel == pytest.approx(NOISE, rel=0.05)
    # ... and on other records the fitted forces are far closer to the truth
    # than the noise: measured 1.5e-4 of the RMS force; bar a tenth of the noise.
    assert rel_rms(df.predict(result.params, val), val_clean) < 0.1 * NOISE
    for name in df.ALGEBRAIC_FREE:  # measured within 1 %; bar 5 %
        assert getattr(result.params, name) == pytest.approx(getattr(truth, name), rel=0.05)


def test_bouc_wen_fit_recovers_forces_within_the_noise() -> None:
    result, _ = bouc_wen_fit()
    val, val_clean = rig_records(SpencerParams.published(), noise=NOISE, seed=2, **BW_VAL)
    assert result.rms_rel == pytest.approx(NOISE, rel=0.1)
    # Levels and motions the fit never saw; the error against the noise-free
    # device is well inside the noise (measured: see docs/dampers.md).
    assert rel_rms(df.predict(result.params, val), val_clean) < 0.25 * NOISE
    # (The fit time is a benchmark, not a test: benchmarks/bench_fit_damper.py.)


def test_device_file_round_trip_is_exact() -> None:
    result, _ = bouc_wen_fit()
    text = device_toml(result.params, input_name="voltage", fit={"data": "x.csv", "rms_n": 1.0,
                       "rms_rel": 0.02, "samples": 10, "records": 1, "levels": [0.0, 2.25],
                       "seconds": 1.0})  # fmt: skip
    import tomllib

    device = device_from_mapping(tomllib.loads(text))
    assert device.params == result.params  # repr() floats read back bit for bit
    assert device.u_max == 2.25
    assert device.damper().model == "bouc-wen"


# --- the command line -----------------------------------------------------------------------


def test_cli_round_trip_with_differentiated_velocity(tmp_path, capsys) -> None:
    data, other, out = tmp_path / "rig.csv", tmp_path / "val.csv", tmp_path / "dev" / "d.toml"
    # the rig in-process (main() is the command line without the start-up cost) ...
    assert main(["rig", "--out", str(data), "--noise", "0.02", "--seed", "1", "--no-velocity"]) == 0
    assert main(["rig", "--out", str(other), "--noise", "0.02", "--seed", "2",
                 "--frequencies", "2.5,4.5", "--amplitudes", "0.0075"]) == 0  # fmt: skip
    assert "wrote" in capsys.readouterr().out
    assert "velocity" not in data.read_text().splitlines()[0]
    # ... the fit through the real command
    py = [sys.executable, "-m", "sim"]
    run = functools.partial(subprocess.run, capture_output=True, text=True, timeout=120)
    r = run([*py, "fit-damper", str(data), "--model", "algebraic", "--out", str(out),
             "--validate", str(other), "--json", "--lag", "0.02"])  # fmt: skip
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)  # one JSON line
    assert r.stdout.count("\n") == 1
    # With the velocity differentiated (SG) the errors are the noise's: measured
    # 0.0201 fit / 0.0200 validate, as with the exact velocity; bar 2.3 %.
    assert NOISE * 0.95 < summary["fit_rms_rel"] < 0.023
    assert NOISE * 0.95 < summary["validate_rms_rel"] < 0.023
    device = load_device(out)
    assert device.model == "algebraic" and device.params.tau == 0.02
    assert device.params.fy_per_amp == pytest.approx(MRDamperParams().fy_per_amp, rel=0.05)
    assert device.fit["validate_rms_rel"] == pytest.approx(summary["validate_rms_rel"])
    assert (out.parent / "d_fit.png").stat().st_size > 10_000
    assert (out.parent / "d_validate.png").stat().st_size > 10_000
    # The data as seen from the device file's folder; no times in the file, so a
    # refit of the same data writes the same bytes.
    assert (device.fit["data"], device.fit["validate_data"]) == ("../rig.csv", "../val.csv")
    first = out.read_bytes()
    assert main(["fit-damper", str(data), "--model", "algebraic", "--out", str(out),
                 "--validate", str(other), "--lag", "0.02"]) == 0  # fmt: skip
    assert out.read_bytes() == first


def _csv(tmp_path, header: str, rows: list[str]):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


GOOD_ROWS = [f"{0.001 * k},{0.01 * math.sin(k / 5)},{-200 * math.cos(k / 5)},{k // 10}"
             for k in range(20)]  # fmt: skip


def scaled(rows: list[str], column: int, factor: float) -> list[str]:
    """``rows`` with one column multiplied by ``factor`` (a unit slip)."""
    out = []
    for row in rows:
        cells = row.split(",")
        cells[column] = repr(float(cells[column]) * factor)
        out.append(",".join(cells))
    return out


# The velocity of GOOD_ROWS' displacement (0.01 sin(200 t)): 2 m/s peak
WITH_VELOCITY = [f"{r.split(',')[0]},{r.split(',')[1]},{2 * math.cos(k / 5)},"
                 + ",".join(r.split(",")[2:]) for k, r in enumerate(GOOD_ROWS)]  # fmt: skip


@pytest.mark.parametrize(
    ("header", "rows", "fragment"),
    [
        ("time,displacement,force", GOOD_ROWS, "exactly one of the columns 'current'"),
        ("time,displacment,force,current", GOOD_ROWS, "did you mean 'displacement'"),
        ("time,force,current", [",".join(r.split(",")[::2][:1] + r.split(",")[2:])
                                for r in GOOD_ROWS], "column 'displacement' is missing"),
        ("time,displacement,force,current", [*GOOD_ROWS[:5], "0.005,nan,1.0,0", *GOOD_ROWS[6:]],
         "row 7, column 'displacement': not a finite number"),
        ("time,displacement,force,current", [*GOOD_ROWS[:5], "0.005,0.0,inf,0", *GOOD_ROWS[6:]],
         "column 'force': not a finite number"),
        ("time,displacement,force,current", [*GOOD_ROWS[:5], "0.0,0.0,1.0,0", *GOOD_ROWS[6:]],
         "row 7: time is not increasing"),
        ("time,displacement,force,current", GOOD_ROWS[:3], "3 samples, fewer than the 5"),
        ("time,displacement,force,current", GOOD_ROWS[:10], "a single input level"),
        ("time,displacement,force,current,voltage", [r + ",1" for r in GOOD_ROWS],
         "exactly one of the columns"),
        ("time,displacement,force,current",
         [",".join([a, b, str(-float(c)), d]) for a, b, c, d in (r.split(",") for r in GOOD_ROWS)],
         "negate the force column"),
        # unit slips, which the fit turned into a message about a fitted parameter
        # (i_max, v0) or into a device 1000 times too weak (kN)
        ("time,displacement,force,current", scaled(GOOD_ROWS, 3, 1000.0),
         "row 12, column 'current': 1000 A is above 100 A, more than any MR damper takes "
         "(the column is in A: mA? divide by 1000)"),
        ("time,displacement,force,current", scaled(GOOD_ROWS, 3, -1.0),
         "row 12, column 'current': -1 A is negative: give its size"),
        ("time,displacement,force,voltage", scaled(GOOD_ROWS, 3, 2250.0),
         "column 'voltage': 2250 V is above 100 V"),
        ("time,displacement,force,current", scaled(GOOD_ROWS, 1, 1000.0),
         "column 'displacement': 1.98669 m is beyond +-0.5 m"),
        # 0.4 sin(200 t) "m" (0.4 mm in mm): 80 m/s, differentiated over 10 samples 81.1
        ("time,displacement,force,current", scaled(GOOD_ROWS, 1, 40.0),
         "the velocity differentiated from column 'displacement' reaches 81.1 m/s"),
        ("time,displacement,velocity,force,current", scaled(WITH_VELOCITY, 2, 1000.0),
         "row 2, column 'velocity': 2000 m/s is beyond +-10 m/s"),
        ("time,displacement,force,current", scaled(GOOD_ROWS, 2, 1e-3),
         "column 'force': the largest |force| is 0.2 N, below the 10 N"),
        ("time,displacement,force,current", scaled(GOOD_ROWS, 2, 1e3),
         "row 2, column 'force': -200000 N is beyond +-100000 N"),
    ],
    ids=["no_level", "misspelled", "missing", "nan", "inf", "time_back", "too_few",
         "one_level", "both_levels", "sign", "current_ma", "current_negative", "voltage_mv",
         "displacement_mm", "velocity_differentiated", "velocity_mm_s", "force_kn",
         "force_mn"],
)  # fmt: skip
def test_bad_data_one_line_exit_2_nothing_written(tmp_path, capsys, header, rows, fragment):
    data = _csv(tmp_path, header, rows)
    out = tmp_path / "out" / "device.toml"
    code = main(["fit-damper", str(data), "--model", "algebraic", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and fragment in err, err
    assert not out.parent.exists()


@pytest.mark.parametrize(
    ("model", "lag", "fragment"),
    [
        ("algebraic", "5", "--lag for model algebraic is the coil lag tau, a finite number in "
         "[0, 1] s, got 5"),
        ("algebraic", "-0.01", "in [0, 1] s, got -0.01"),
        ("bouc-wen", "0", "--lag for model bouc-wen is the voltage filter rate eta, a finite "
         "number in (0, 1e+09] 1/s, got 0"),
    ],
    ids=["tau_seconds", "tau_negative", "eta_zero"],
)  # fmt: skip
def test_a_bad_lag_names_the_flag(tmp_path, capsys, model, lag, fragment) -> None:
    """It said 'MR damper: tau: input should be ...' (after reading the data), not --lag."""
    data = _csv(tmp_path, "time,displacement,force,current", GOOD_ROWS)
    out = tmp_path / "out" / "device.toml"
    assert main(["fit-damper", str(data), "--model", model, "--out", str(out), "--lag", lag]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err
    assert not out.parent.exists()


def test_a_byte_order_mark_is_read_as_nothing(tmp_path) -> None:
    """Excel's 'CSV UTF-8' starts with a BOM: it was "unknown column '\\ufeffrecord'"."""
    plain = _csv(tmp_path, "record,time,displacement,force,current",
                 [f"{r.split(',')[-1]},{r}" for r in GOOD_ROWS])  # fmt: skip
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    (want, level), (got, got_level) = read_records(plain), read_records(bom)
    assert got_level == level == "current" and len(got) == len(want) == 2
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a.force, b.force)


def test_bad_data_through_the_real_command(tmp_path) -> None:
    one_level = [",".join([*r.split(",")[:3], "1.0"]) for r in GOOD_ROWS]
    data = _csv(tmp_path, "time,displacement,force,current", one_level)
    out = tmp_path / "device.toml"
    r = subprocess.run([sys.executable, "-m", "sim", "fit-damper", str(data), "--model",
                        "bouc-wen", "--out", str(out)], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "single input level" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"model": "magic"}, "model: must be one of"),
        ({"model": "algebraic", "params": {"c0": 1.0}}, "[params] c0: unknown key"),
        ({"model": "algebraic", "params": {"v0": -1.0}}, "[params] v0: input should be greater"),
        ({"model": "bouc-wen", "params": {"n": 0.5}}, "[params] n: input should be greater"),
        ({"model": "algebraic", "colour": "red"}, "colour: unknown key"),
    ],
    ids=["model", "unknown", "negative", "exponent", "top_unknown"],
)
def test_device_file_schema_refuses_bad_files(data, fragment) -> None:
    with pytest.raises(UserError) as info:
        device_from_mapping(data, source="device file 'd.toml'")
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_load_device_names_a_missing_file(tmp_path) -> None:
    with pytest.raises(UserError, match=r"device file .* not found"):
        load_device(tmp_path / "none.toml")


def test_resolve_device_takes_a_path_or_an_inline_table(tmp_path) -> None:
    text = device_toml(MRDamperParams(fy_per_amp=600.0), input_name="current")
    (tmp_path / "d.toml").write_text(text)
    by_path = resolve_device("d.toml", base_dir=tmp_path)
    import tomllib

    inline = resolve_device(tomllib.loads(text), source="scenario [damper.device]")
    assert by_path.params == inline.params == MRDamperParams(fy_per_amp=600.0)
    assert by_path.describe()["device_sha256"] and resolve_device(None) is None
    with pytest.raises(UserError, match=r"scenario \[damper.device\]: \[params\] v0"):
        resolve_device({"model": "algebraic", "params": {"v0": 0.0}},
                       source="scenario [damper.device]")  # fmt: skip


def test_fit_damper_replaces_a_fitted_device_file_only(tmp_path, capsys) -> None:
    """A refit replaces the device file a fit wrote; a hand-written device file (no
    [fit] table) or another file is left as it is, unless --force."""
    from sim.cli import main

    data = tmp_path / "rig.csv"
    assert main(["rig", "--out", str(data), "--seed", "1", "--frequencies", "2.5,4.5"]) == 0
    hand = tmp_path / "hand.toml"
    hand.write_text(device_toml(MRDamperParams(), input_name="current"))  # written by hand
    notes = tmp_path / "notes.toml"
    notes.write_text("# my notes\n")
    fit = ["fit-damper", str(data), "--model", "algebraic"]
    for path in (hand, notes):
        before = path.read_bytes()
        capsys.readouterr()
        assert main([*fit, "--out", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "not written by fit-damper" in err, err
        assert path.read_bytes() == before
    assert main([*fit, "--out", str(hand), "--force"]) == 0
    assert load_device(hand).fit is not None  # now a fit's file: a refit replaces it
    assert main([*fit, "--out", str(hand)]) == 0
    # The data given as --out: refused for its suffix, not offered --force (which
    # would then fail on the suffix)
    before = data.read_bytes()
    capsys.readouterr()
    assert main([*fit, "--out", str(data)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "must end in .toml" in err and "--force" not in err, err
    assert data.read_bytes() == before


def test_a_device_s_input_bound_is_what_a_fit_reads() -> None:
    """A rig of any valid device writes data fit-damper accepts: the device file's
    u_max bound, the algebraic i_max bound and fit-damper's level bound are one number
    (a device with u_max = 150 V made a rig CSV that fit-damper then refused)."""
    from models.device import BoucWenParamsSchema
    from models.mr_damper import MAX_INPUT

    def upper(model, name):
        return next(c.le for c in model.model_fields[name].metadata if hasattr(c, "le"))

    assert upper(BoucWenParamsSchema, "u_max") == MAX_INPUT == df.MAX_LEVEL
    assert upper(MRDamperParams, "i_max") == MAX_INPUT
