"""``ocsw calibrate`` on the command line: the calibrated config it writes differs from its input
only in the fitted values (comments, layout and other keys kept, a provenance comment added), a
``--target`` config receives the fit, and bad holds files are one-line errors (exit 3) naming the
row. Also the TOML rewriter and the holds CSV reader behind it. The lab runs are those of
``calibration_lab`` (fixtures ``lab`` and ``small_lab``); the fit itself: ``test_calibrate``.
"""

from __future__ import annotations

import hashlib
import json

import pytest
import typer
from calibration_lab import LAB_TOML, STARTED_AT, TRUE
from typer.testing import CliRunner

from ocs_workbench.cli.calibrate_cmd import calibrate as calibrate_cmd
from ocs_workbench.config import load_config
from ocs_workbench.errors import ConfigError, InputDataError
from ocs_workbench.io.calibration_io import read_holds_csv, rewrite_toml_values


def _app():
    app = typer.Typer()

    @app.callback()
    def _root() -> None:
        pass

    app.command("calibrate")(calibrate_cmd)
    return app


def _cli(*args):
    return CliRunner().invoke(_app(), ["calibrate", *map(str, args)])


# ---------------------------------------------------------------- CLI and the written config


def test_cli_writes_a_config_that_differs_only_in_the_fitted_values(lab, tmp_path):
    out = tmp_path / "calibrated.toml"
    res = _cli(lab["run"], "--loads", lab["holds"], "--config", lab["config"], "--out", out, "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    params = {p["name"]: p for p in report["parameters"]}
    assert set(TRUE) <= set(params)
    for name, true in TRUE.items():
        tol = 1e-3 if "position" in name else 0.01 * true
        assert abs(params[name]["fitted"] - true) < tol and params[name]["std_error"] > 0
    assert len(report["holds"]) == 18 and len(report["holds"][0]["residuals_um"]) == 5
    assert report["residual_rms_um"] < 1.0 and report["warnings"] == []

    cfg = load_config(out)  # loads and validates
    assert cfg.slider.spring_positions_m == pytest.approx((-0.41, 0.41), abs=1e-3)
    old = lab["config"].read_text(encoding="utf-8").splitlines()
    new = out.read_text(encoding="utf-8").splitlines()
    added = [line for line in new if line.startswith("# ocsw calibrate:")]
    assert len(added) == 1 and len(new) == len(old) + 1
    comment = added[0]
    sha = hashlib.sha256(lab["run"].read_bytes()).hexdigest()
    assert "lab.parquet" in comment and sha in comment and STARTED_AT in comment
    assert new.index(comment) == old.index("[slider]")  # right above the [slider] header
    rest = [line for line in new if line != comment]
    changed = [(a, b) for a, b in zip(old, rest, strict=True) if a != b]
    assert sorted(a.split("=")[0].strip() for a, _ in changed) == [
        "bending_stiffness_Nm2",
        "spring_positions_m",
        "spring_stiffness_N_m",
    ]
    for a, b in changed:  # inline comments kept
        assert ("#" in a) == ("#" in b) and (a.partition("#")[2] == b.partition("#")[2])
    assert "spring_stiffness_N_m = [2375." in "\n".join(new)  # scalar -> [left, right]

    table = _cli(lab["run"], "--loads", lab["holds"], "--config", lab["config"], "--out", tmp_path / "t.toml")
    assert table.exit_code == 0, table.output
    text = table.stdout
    for lab_text in ("EI [N m^2]", "k_L [N/m]", "k_R [N/m]", "s_L [m]", "s_R [m]", "->", "±", "rms", "wrote"):
        assert lab_text in text, text
    assert (tmp_path / "t.toml").read_text(encoding="utf-8") == out.read_text(encoding="utf-8")


def test_cli_target_writes_the_fit_into_the_track_config(lab, tmp_path):
    frames = "".join(
        f'[[sensors.frame]]\ncolumn = "frame_{i}_mm"\nx_m = {x}\noffset_mm = -60.0\n\n'
        for i, x in ((1, -0.42), (2, 0.42))
    )
    track = tmp_path / "track.toml"
    track.write_text(
        LAB_TOML.replace('frame = "fixed"\ntare_window_s = [0.0, 0.4]\n', "").replace("[model]", frames + "[model]"),
        encoding="utf-8",
    )
    out = tmp_path / "track-calibrated.toml"
    res = _cli(lab["run"], "-l", lab["holds"], "-c", lab["config"], "-o", out, "--target", track)
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.sensors.frame_mode == "measured" and len(cfg.sensors.frame_laser) == 2
    assert cfg.slider.spring_stiffness_N_m == pytest.approx((2375.0, 2575.0), rel=1e-3)
    old, new = track.read_text().splitlines(), out.read_text().splitlines()
    assert (
        len(new) == len(old) + 1
        and sum(a != b for a, b in zip(old, [x for x in new if "ocsw calibrate" not in x], strict=True)) == 3
    )


def test_cli_refuses_to_overwrite_its_input_and_needs_a_fixed_frame(lab, tmp_path):
    res = _cli(lab["run"], "--loads", lab["holds"], "--config", lab["config"], "--out", lab["config"])
    assert res.exit_code == 2 and "must differ" in res.stderr
    track = tmp_path / "track.toml"
    track.write_text(LAB_TOML.replace('frame = "fixed"\n', 'frame = "free"\n'), encoding="utf-8")
    res = _cli(lab["run"], "--loads", lab["holds"], "--config", track, "--out", tmp_path / "o.toml")
    assert res.exit_code == 2 and 'frame = "fixed"' in res.stderr, res.stderr


# ---------------------------------------------------------------- bad holds


def _bad(small_lab, rows, header="start_s,end_s,force_N,x_m"):
    path = small_lab["dir"] / "bad.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    res = _cli(small_lab["run"], "--loads", path, "--config", small_lab["config"], "--out", small_lab["dir"] / "o.toml")
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 3 and len(lines) == 1, (res.exit_code, res.output)
    assert not (small_lab["dir"] / "o.toml").exists()
    return lines[0]


GOOD = ["1.0,5.0,100,-0.3", "5.5,9.5,100,0.0", "10.0,14.0,100,0.3"]


def test_small_good_run_calibrates(small_lab):
    path = small_lab["dir"] / "good.csv"
    path.write_text("start_s,end_s,force_N,x_m\n" + "\n".join(GOOD) + "\n", encoding="utf-8")
    res = _cli(small_lab["run"], "--loads", path, "--config", small_lab["config"], "--out", small_lab["dir"] / "g.toml")
    assert res.exit_code == 0, res.output
    (small_lab["dir"] / "g.toml").unlink()


def test_overlapping_windows_are_an_error_naming_the_row(small_lab):
    msg = _bad(small_lab, [GOOD[0], "4.0,9.5,100,0.0", GOOD[2]])
    assert "hold row 2 (line 3)" in msg and "overlaps hold row 1" in msg, msg


def test_a_hold_without_data_is_an_error(small_lab):
    msg = _bad(small_lab, [*GOOD, "50.0,54.0,100,0.1"])  # after the run's end (40 s)
    assert "hold row 4" in msg and "has no data" in msg and "the run covers" in msg, msg
    msg = _bad(small_lab, [*GOOD, "30.2,31.8,100,0.1"])  # every laser NaN there
    assert "hold row 4" in msg and "every laser is NaN" in msg, msg


def test_too_few_positions_is_an_error_saying_how_many_are_needed(small_lab):
    msg = _bad(small_lab, ["1.0,5.0,100,-0.3", "5.5,9.5,200,-0.3", "10.0,14.0,100,0.3"])
    assert "too few positions" in msg and "2 distinct position(s)" in msg and "at least 3" in msg, msg


def test_nonpositive_force_and_missing_columns_are_errors(small_lab):
    msg = _bad(small_lab, [GOOD[0], "5.5,9.5,0,0.0", GOOD[2]])
    assert "hold row 2 (line 3)" in msg and "force_N must be > 0" in msg, msg
    msg = _bad(small_lab, GOOD, header="start_s,end_s,force_n,x_m")
    assert "missing column(s) 'force_N'; did you mean 'force_n'?" in msg, msg
    msg = _bad(small_lab, [GOOD[0], "5.5,9.5,abc,0.0", GOOD[2]])
    assert "hold row 2 (line 3)" in msg and "not a number" in msg, msg
    msg = _bad(small_lab, ["0.2,5.0,100,-0.3", *GOOD[1:]])
    assert "hold row 1" in msg and "tare window" in msg, msg


def test_explicit_settle_longer_than_a_hold_is_an_error(small_lab):
    path = small_lab["dir"] / "ok.csv"
    path.write_text("start_s,end_s,force_N,x_m\n" + "\n".join(GOOD) + "\n", encoding="utf-8")
    res = _cli(
        small_lab["run"], "--loads", path, "--config", small_lab["config"], "--out", small_lab["dir"] / "s.toml",
        "--settle-s", "4.5",
    )  # fmt: skip
    assert res.exit_code == 3 and "hold row 1" in res.stderr and "--settle-s" in res.stderr, res.output


# ---------------------------------------------------------------- TOML editing and the holds CSV


def test_toml_rewrite_keeps_everything_else_byte_identical():
    text = (
        '# head\r\n[slider]\r\nlength_m = 0.8\r\n"bending_stiffness_Nm2" = 1720  # EI\r\n'
        "spring_stiffness_N_m = [\r\n  2500.0,  # left\r\n  2500.0,\r\n]\r\nspring_positions_m = [-0.4, 0.4]   # x\r\n"
        "[sensors.extra]\r\nspring_positions_m = [1, 2]\r\n"
    )
    new = rewrite_toml_values(
        text,
        "slider",
        {
            "bending_stiffness_Nm2": 1857.7216,
            "spring_stiffness_N_m": [2374.5, 2575.0],
            "spring_positions_m": [-0.41, 0.41],
        },
        comment="# calibrated",
    )
    assert new == (
        '# head\r\n# calibrated\r\n[slider]\r\nlength_m = 0.8\r\n"bending_stiffness_Nm2" = 1857.722 # EI\r\n'
        "spring_stiffness_N_m = [2374.5, 2575.0]\r\nspring_positions_m = [-0.41, 0.41] # x\r\n"
        "[sensors.extra]\r\nspring_positions_m = [1, 2]\r\n"
    )
    with pytest.raises(ConfigError, match=r"cannot find 'damping_ratio = \.\.\.'"):
        rewrite_toml_values(text, "slider", {"damping_ratio": 0.02})


def test_holds_csv_reader(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("# weights of the depot rig\nx_m,force_N,start_s,end_s,note\n0.1,98.1,1,5,a\n\n-0.2,49,6,9,b\n")
    h = read_holds_csv(path)
    assert h.x_m.tolist() == [0.1, -0.2] and h.start_s.tolist() == [1, 6] and h.line.tolist() == [3, 5]
    with pytest.raises(InputDataError, match="holds file not found"):
        read_holds_csv(tmp_path / "none.csv")
    path.write_text("start_s,end_s,force_N\n")
    with pytest.raises(InputDataError, match="missing column"):
        read_holds_csv(path)
