"""Shared fixtures: the shipped configs (paths resolved from the repository root, so the suite
runs from any directory) and one session-scoped simulated run per kind of run the tests need.

Runs (default config: five strip lasers, two frame lasers, 5 kHz, 160 km/h):

- ``clean_sim``: 120 m, no hard spot, no contact loss, no dropout, no spike (3 µm noise);
  ``clean_run`` is its Parquet file;
- ``measured_run``: 250 m at 10 µm noise, no dropout or spike, in memory (the estimator's
  accuracy targets are stated at 10 µm);
- ``free_run``: the same strip on a free frame, 120 m at 1 µm noise, in memory;
- ``dirty_run``: 800 m with two hard spots and a contact loss placed on 16384-row block boundaries,
  dropouts and spikes, written with its truth and masts; ``dirty_analysed`` is its Python-API
  analysis and ``dirty_outputs`` its ``ocsw analyze`` output directory;
- ``lab_run``: the fixed-frame lab rig of ``configs/paper-section5.toml`` holding five weights.

Runs shared by a pair of test modules, built by a helper module beside them:

- ``lab`` and ``small_lab`` (``test_calibrate``, ``test_calibrate_cli``): the calibration lab rig
  of ``calibration_lab``, a TRUE strip holding 18 weights and a short nominal run with a NaN gap;
- ``cfg_path`` and ``runs`` (``test_reports``, ``test_compare``): the 200 m-section config and the
  analysed runs of one line of ``line_runs``.

The helper modules (``reader_files``, ``calibration_lab``, ``line_runs``) are imported by name:
pytest puts this directory on ``sys.path``; their asserts are rewritten like the tests'.
"""

from __future__ import annotations

# first, before numpy loads: importing ocs_workbench sets single-threaded BLAS, as in the batch
# workers (test_batch compares their outputs with in-process ones for equality)
import ocs_workbench

# isort: split
import dataclasses
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from ocs_workbench.cli.main import app
from ocs_workbench.config import Config, load_config
from ocs_workbench.simulate import simulate_lab_run, simulate_run, write_simulation

pytest.register_assert_rewrite("reader_files", "calibration_lab", "line_runs")

import calibration_lab  # noqa: E402  (after the rewrite hook)
import line_runs  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"

DIRTY_FS_HZ, DIRTY_SPEED_KMH, DIRTY_BLOCK_ROWS = 5000.0, 160.0, 16384


def _chainage_of_row(row: int) -> float:
    """Chainage (m) of a row of the dirty run (it starts at 0 m, constant speed)."""
    return row / DIRTY_FS_HZ * DIRTY_SPEED_KMH / 3.6


# events on block boundaries: a hard spot centred on one, another 3 m past one, a contact loss
# straddling a third; (chainage_m, amplitude_N, duration_s)
DIRTY_HARD_SPOTS = [
    (_chainage_of_row(2 * DIRTY_BLOCK_ROWS), 900.0, 0.006),
    (_chainage_of_row(5 * DIRTY_BLOCK_ROWS) + 3.0, 800.0, 0.005),
]
DIRTY_LOSSES = [(_chainage_of_row(4 * DIRTY_BLOCK_ROWS) - 0.3, None, 0.02)]
LAB_HOLDS = [  # (force_N, x_m, start_s, end_s)
    (110.0, -0.25, 1.0, 3.0),
    (150.0, -0.4, 4.0, 6.0),
    (150.0, -0.2, 7.0, 9.0),
    (80.0, 0.0, 10.0, 12.0),
    (200.0, 0.3, 13.0, 15.0),
]


# ---------------------------------------------------------------- configs


@pytest.fixture(scope="session")
def default_toml() -> Path:
    """configs/default.toml, absolute."""
    return CONFIGS / "default.toml"


@pytest.fixture(scope="session")
def paper_toml() -> Path:
    """configs/paper-section5.toml, absolute."""
    return CONFIGS / "paper-section5.toml"


@pytest.fixture(scope="session")
def table1_toml() -> Path:
    """configs/paper-table1.toml, absolute."""
    return CONFIGS / "paper-table1.toml"


@pytest.fixture(scope="session")
def paper_config(paper_toml) -> Config:
    """configs/paper-section5.toml: five lasers, fixed frame, no frame lasers."""
    return load_config(paper_toml)


@pytest.fixture(scope="session")
def default_config(default_toml) -> Config:
    """configs/default.toml: five strip lasers and two frame lasers (offset -60 mm)."""
    return load_config(default_toml)


@pytest.fixture(scope="session")
def table1_config(table1_toml) -> Config:
    """configs/paper-table1.toml: the seed paper's Table 1 strip."""
    return load_config(table1_toml)


@pytest.fixture(scope="session")
def free_config(default_config) -> Config:
    """The default strip and lasers on a free frame (frame lasers ignored)."""
    return dataclasses.replace(default_config, sensors=dataclasses.replace(default_config.sensors, frame_mode="free"))


# ---------------------------------------------------------------- runs


@pytest.fixture(scope="session")
def clean_sim(default_config):
    """A clean 120 m simulation (no hard spots, no losses, no dropouts, no spikes; 3 µm noise)."""
    return simulate_run(default_config, length_m=120, speed_kmh=160, seed=3, hard_spots=[], contact_losses=[],
                        dropouts=False, spikes=False)  # fmt: skip


@pytest.fixture(scope="session")
def clean_run(clean_sim, tmp_path_factory):
    """``clean_sim`` written: ``(path, table)`` of its Parquet file (masts and truth beside it)."""
    path = tmp_path_factory.mktemp("clean") / "clean.parquet"
    clean_sim.write(path)
    return path, pq.read_table(path)


@pytest.fixture(scope="session")
def measured_run(default_config):
    """A 250 m measured-frame simulation at 10 µm noise, no dropouts or spikes (random events)."""
    return simulate_run(default_config, length_m=250, speed_kmh=160, seed=11, noise_um=10, dropouts=False, spikes=False)


@pytest.fixture(scope="session")
def free_run(free_config):
    """A 120 m free-frame simulation at 1 µm noise, no dropouts or spikes."""
    return simulate_run(free_config, length_m=120, speed_kmh=160, seed=5, noise_um=1, dropouts=False, spikes=False)


@pytest.fixture(scope="session")
def dirty_run(default_config, tmp_path_factory):
    """The 800 m dirty run's files (``run``, ``truth``, ``masts``, ``events``) and what was injected."""
    paths = write_simulation(
        tmp_path_factory.mktemp("dirty") / "line7.parquet",
        default_config,
        length_m=800,
        speed_kmh=DIRTY_SPEED_KMH,
        fs_hz=DIRTY_FS_HZ,
        seed=7,
        noise_um=3.0,
        hard_spots=DIRTY_HARD_SPOTS,
        contact_losses=DIRTY_LOSSES,
        dropout_rate_hz=2.0,
        spike_rate_hz=3.0,
    )
    return {**paths, "hard_spots": DIRTY_HARD_SPOTS, "losses": DIRTY_LOSSES, "block_rows": DIRTY_BLOCK_ROWS}


@pytest.fixture(scope="session")
def dirty_analysed(dirty_run, default_toml):
    """``ocs_workbench.analyze`` of the dirty run (config given by path) in one block, rows kept,
    with its masts."""
    return ocs_workbench.analyze(dirty_run["run"], str(default_toml), masts=dirty_run["masts"])


@pytest.fixture(scope="session")
def dirty_outputs(dirty_run, default_toml, tmp_path_factory):
    """``ocsw analyze`` of the dirty run (no recording): the output directory and the CLI result."""
    out_dir = tmp_path_factory.mktemp("out")
    args = ["analyze", str(dirty_run["run"]), "--config", str(default_toml), "--out-dir", str(out_dir),
            "--masts", str(dirty_run["masts"]), "--no-recording"]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return out_dir, res


@pytest.fixture(scope="session")
def lab_run(paper_config):
    """The paper-section5 fixed rig holding ``LAB_HOLDS`` (1 µm noise): ``(holds, simulation)``."""
    return LAB_HOLDS, simulate_lab_run(paper_config, LAB_HOLDS, noise_um=1.0, seed=3)


# ---------------------------------------------------------------- runs of two modules each


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    """Real files: nominal lab config, the TRUE strip's lab run (3 µm noise), the holds CSV."""
    return calibration_lab.write_lab(tmp_path_factory.mktemp("calibrate"))


@pytest.fixture(scope="session")
def small_lab(tmp_path_factory):
    """A short lab run (1 kHz, nominal strip) with every laser NaN over 30-32 s."""
    return calibration_lab.write_small_lab(tmp_path_factory.mktemp("calibrate_small"))


@pytest.fixture(scope="session")
def cfg_path(tmp_path_factory) -> Path:
    """configs/default.toml with 200 m sections (the report and compare runs)."""
    return line_runs.write_sections_config(tmp_path_factory.mktemp("cfg"))


@pytest.fixture(scope="session")
def runs(cfg_path, tmp_path_factory) -> dict[str, Path]:
    """The analysed runs of one line (``line_runs``): their ``*.summary.json`` by name."""
    return line_runs.write_runs(cfg_path, tmp_path_factory.mktemp("runs"))
