"""Config loading: every documented error pins its message and exit code (docs/data-format.md)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from ocs_workbench.cli.main import app
from ocs_workbench.config import load_config
from ocs_workbench.errors import EXIT_USAGE, ConfigError

MINIMAL = """
[slider]
length_m = 0.8
line_density_kg_m = 2.5
bending_stiffness_Nm2 = 1720.0
spring_stiffness_N_m = 2500.0
spring_positions_m = [-0.4, 0.4]

[sensors]
base_height_m = 4.1
frame = "free"
{lasers}
"""
LASERS = "".join(
    f'\n[[sensors.laser]]\ncolumn = "laser_{i}_mm"\nx_m = {x}\n' for i, x in enumerate([-0.4, 0.0, 0.4], 1)
)


def write(tmp_path, text, name="cfg.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_minimal_config_gets_documented_defaults(tmp_path):
    cfg = load_config(write(tmp_path, MINIMAL.format(lasers=LASERS)))
    assert cfg.slider.spring_stiffness_N_m == (2500.0, 2500.0)
    assert cfg.slider.damping_ratio == 0.03
    assert cfg.detection.hard_spot_accel_m_s2 == 490.0 and cfg.detection.accel_band_hz == 200.0
    assert cfg.sensors.frame_mode == "free" and cfg.sensors.strip_height_m == 0.0


def test_shipped_configs_load(default_toml, paper_toml, table1_toml):
    assert load_config(table1_toml).slider.length_m == 1.0
    s5 = load_config(paper_toml)
    assert s5.sensors.frame_mode == "fixed" and s5.sensors.tare_window_s == (0.0, 0.4)
    d = load_config(default_toml)
    assert d.sensors.frame_mode == "measured" and len(d.sensors.frame_laser) == 2
    assert len(d.sensors.laser) == 5 and d.simulation.fs_hz == 5000.0
    left, right = d.slider.spring_positions_m
    assert -d.slider.length_m / 2 < left and right < d.slider.length_m / 2  # inboard supports


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            ("spring_stiffness_N_m = 2500.0", "spring_stifness_N_m = 2500.0"),
            "[slider]: unknown key 'spring_stifness_N_m'; did you mean 'spring_stiffness_N_m'?",
        ),
        (("[sensors]", "[sensor]"), "unknown section [sensor]; did you mean 'sensors'?"),
        (("length_m = 0.8", "length_m = -0.8"), "[slider].length_m: must be > 0, got -0.8"),
        (("length_m = 0.8", 'length_m = "long"'), "[slider].length_m: must be a number, got 'long'"),
        (
            ("spring_positions_m = [-0.4, 0.4]", "spring_positions_m = [-0.5, 0.4]"),
            "[slider].spring_positions_m: -0.5 m lies outside the strip [-0.4, 0.4] m",
        ),
        (
            ("spring_positions_m = [-0.4, 0.4]", "spring_positions_m = [0.4, -0.4]"),
            "[slider].spring_positions_m: left must be < right",
        ),
        (
            ('frame = "free"', 'frame = "measurd"'),
            "must be one of ['measured', 'free', 'fixed'], got 'measurd'; did you mean 'measured'?",
        ),
        (('frame = "free"', 'frame = "measured"'), "mode 'measured' needs at least one [[sensors.frame]] laser"),
        (("bending_stiffness_Nm2 = 1720.0\n", ""), "[slider]: missing required key 'bending_stiffness_Nm2'"),
        (("x_m = 0.0", "x_m = 0.45"), "laser 'laser_2_mm' (#2) at x_m = 0.45 m lies outside the strip"),
        (("x_m = 0.0", "x_m = 0.4"), "[sensors].laser: two lasers at one position x_m = 0.4 m"),
        (
            ("x_m = 0.0", "x_m = 0.0\noffst_mm = 1.0"),
            "[sensors].laser[2]: unknown key 'offst_mm'; did you mean 'offset_mm'?",
        ),
    ],
)
def test_config_errors_name_file_section_key(tmp_path, edit, message):
    text = MINIMAL.format(lasers=LASERS).replace(*edit, 1)
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert message in str(err.value)
    assert str(path) in str(err.value)
    assert err.value.exit_code == EXIT_USAGE


def test_fewer_than_three_lasers_says_why(tmp_path):
    two = "".join(f'\n[[sensors.laser]]\ncolumn = "l{i}"\nx_m = {x}\n' for i, x in enumerate([-0.4, 0.4]))
    with pytest.raises(
        ConfigError, match="at least 3 strip lasers are needed to separate heave, pitch and bending, got 2"
    ):
        load_config(write(tmp_path, MINIMAL.format(lasers=two)))


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[slider\nlength_m = 1"))
    with pytest.raises(ConfigError, match="missing required section \\[sensors\\]"):
        load_config(write(tmp_path, MINIMAL.split("[sensors]")[0]))


def test_both_frame_spellings_are_accepted(tmp_path):
    frames = '\n[[sensors.frame]]\ncolumn = "frame_1_mm"\nx_m = -0.4\noffset_mm = -60.0\n'
    text = MINIMAL.format(lasers=LASERS + frames).replace('frame = "free"\n', "")
    cfg = load_config(write(tmp_path, text))
    assert cfg.sensors.frame_mode == "measured" and cfg.sensors.frame_laser[0].offset_mm == -60.0
    text2 = MINIMAL.format(lasers=LASERS + frames.replace("sensors.frame]", "sensors.frame_laser]"))
    text2 = text2.replace('frame = "free"', 'frame = "measured"')
    assert load_config(write(tmp_path, text2, "b.toml")).sensors.frame_laser[0].column == "frame_1_mm"


def test_cli_config_error_is_one_line_exit_2(tmp_path):
    path = write(tmp_path, MINIMAL.format(lasers=LASERS).replace("length_m = 0.8", "lenght_m = 0.8"))
    res = CliRunner().invoke(app, ["model", "--config", str(path)])
    assert res.exit_code == EXIT_USAGE
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "did you mean 'length_m'?" in lines[0]
    assert "Traceback" not in res.output


def test_packaged_default_config_is_the_shipped_one(default_toml):
    from ocs_workbench.data import default_config_path

    assert default_config_path().read_bytes() == default_toml.read_bytes()
