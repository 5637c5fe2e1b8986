"""Bad input and faults (issue 10): nothing crashes, nothing is lost, every problem is reported.

Property tests (hypothesis) over the reader and ``ocsw analyze``: every example either analyses
or ends with the contract's exit code and one stderr line. The default profile keeps the suite
fast; ``HYPOTHESIS_PROFILE=thorough`` runs many more examples by hand.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from ocs_workbench.cli.main import app
from ocs_workbench.config import load_config
from ocs_workbench.errors import OcsError
from ocs_workbench.io.reader import read_run
from ocs_workbench.simulate import simulate_run

settings.register_profile(
    "default",
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
settings.register_profile(
    "thorough",
    max_examples=400,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

CFG_PATH = str(Path(__file__).resolve().parent.parent / "configs" / "default.toml")
CFG = load_config(CFG_PATH)
LASERS = [las.column for las in CFG.sensors.laser] + [las.column for las in CFG.sensors.frame_laser]
UNITS = {"time_s": "s", "chainage_m": "m", "speed_kmh": "km/h"}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (Linux: SigCgt in /proc/<pid>/status)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next((line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), "0")
    return bool(int(caught, 16) >> (sig - 1) & 1)


# ------------------------------------------------------------------ reader over random schemas


@st.composite
def random_tables(draw):
    n = draw(st.integers(0, 40))
    cols: dict[str, pa.Array] = {}
    fields = []
    dt = draw(st.sampled_from(["ok", "dup", "back", "nan", "inf", "gap"]))
    t = np.arange(n) / 5000.0
    if n > 3:
        k = draw(st.integers(1, n - 2))
        if dt == "dup":
            t[k] = t[k - 1]
        elif dt == "back":
            t[k] = t[k - 1] - 1e-3
        elif dt == "nan":
            t[k] = np.nan
        elif dt == "inf":
            t[k] = np.inf
        elif dt == "gap":
            t[k:] += 0.5
    ch_kind = draw(st.sampled_from(["inc", "dec", "reverse", "still", "nan"]))
    c = np.arange(n) * 0.01
    if ch_kind == "dec":
        c = c[::-1].copy()
    elif ch_kind == "reverse" and n > 3:
        c[n // 2 :] = c[n // 2] - (c[n // 2 :] - c[n // 2])
    elif ch_kind == "still":
        c[:] = 5.0
    elif ch_kind == "nan" and n > 1:
        c[n // 2] = np.nan
    base = {"time_s": t, "chainage_m": c}
    if draw(st.booleans()):
        base["speed_kmh"] = np.full(n, 160.0)
    for name in LASERS:
        if draw(st.integers(0, 9)) == 0:
            continue  # missing column
        kind = draw(st.sampled_from(["f32", "f64", "f64", "int", "str", "bool"]))
        v = 1100.0 + np.arange(n) * 0.01
        if n:
            for _ in range(draw(st.integers(0, 3))):
                v[draw(st.integers(0, n - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e12, -50.0]))
        if kind == "int":
            base[name] = np.clip(np.nan_to_num(v, nan=0, posinf=0, neginf=0), -2e9, 2e9).astype(np.int32)
        elif kind == "str":
            base[name] = np.array([str(x) for x in v], dtype=object)
        elif kind == "bool":
            base[name] = v > 1100.1
        else:
            base[name] = v.astype(np.float32 if kind == "f32" else np.float64)
    names = list(base) + (["junk"] if draw(st.booleans()) else [])
    order = draw(st.permutations(names))
    for name in order:
        values = base.get(name, np.zeros(n))
        unit_choice = draw(st.sampled_from(["right", "right", "none", "wrong"]))
        unit = UNITS.get(name, "mm" if name.endswith("_mm") else None)
        meta = None
        if unit and unit_choice == "right":
            meta = {"unit": unit}
        elif unit and unit_choice == "wrong":
            meta = {"unit": "furlong"}
        arr = pa.array(values)
        cols[name] = arr
        fields.append(pa.field(name, arr.type, metadata=meta))
    return pa.Table.from_arrays(list(cols.values()), schema=pa.schema(fields))


@given(table=random_tables())
def test_reader_reads_or_names_the_problem(tmp_path, table):
    path = Path(tempfile.mkdtemp(dir=tmp_path)) / "run.parquet"  # one folder per example
    pq.write_table(table, path)
    before = _sha(path)
    try:
        run = read_run(path, CFG)
    except OcsError as exc:
        assert exc.exit_code == 3
        msg = str(exc)
        assert "\n" not in msg and str(path) in msg and len(msg) < 2000
    else:
        assert run.n_samples == table.num_rows >= 2
        assert np.all(np.diff(run.time_s) > 0)
        finite = run.laser_range_m[np.isfinite(run.laser_range_m)]
        assert np.all((finite > -1.0) & (finite < 21.0))  # absurd readings became NaN
    assert _sha(path) == before  # the input is never modified


# ------------------------------------------------------------------ analyze over dirty data


@st.composite
def dirt(draw):
    return {
        "bursts": draw(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 14000), st.integers(1, 400)), max_size=4)),
        "spikes": draw(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 14000), st.floats(-8, 8)), max_size=6)),
        "absurd": draw(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 14000)), max_size=3)),
        "gap": draw(st.one_of(st.none(), st.tuples(st.integers(100, 13000), st.integers(1, 50)))),
        "stand": draw(st.one_of(st.none(), st.tuples(st.integers(100, 12000), st.integers(10, 2000)))),
        "reverse": draw(st.booleans()),
    }


_NONE = {"bursts": [], "spikes": [], "absurd": [], "gap": None, "stand": None, "reverse": False}


@given(d=dirt())
# failing examples found by this test, kept as regressions:
@example(d={**_NONE, "bursts": [(5, 0, 1)]})  # a frame-laser dropout was not reported
@example(d={**_NONE, "gap": (6000, 50)})  # a gap in time_s made a false hard spot (filters assume uniform steps)
@example(d={**_NONE, "absurd": [(2, 7000)]})  # a 1e12 mm reading
@example(d={**_NONE, "bursts": [(0, 3363, 4)], "gap": (3353, 7)})  # a dropout just after a gap: false hard spot
def test_analyze_dirty_runs_never_crashes_or_false_alarms(tmp_path, clean_run, d):
    tmp_path = Path(tempfile.mkdtemp(dir=tmp_path))  # one folder per example
    _, table = clean_run
    cols = {name: table.column(name).to_numpy().copy() for name in table.column_names}
    n = len(cols["time_s"])
    for j, start, length in d["bursts"]:
        cols[LASERS[j]][start : start + length] = np.nan
    for j, row, size in d["spikes"]:
        if 0 < row < n - 1:
            cols[LASERS[j]][row] += size
    for j, row in d["absurd"]:
        cols[LASERS[j]][min(row, n - 1)] = 1e12
    if d["stand"] is not None:  # the vehicle stops: chainage holds, time goes on
        s, length = d["stand"]
        e = min(s + length, n)
        cols["chainage_m"][s:e] = cols["chainage_m"][s]
        cols["chainage_m"][e:] -= cols["chainage_m"][e] - cols["chainage_m"][s] if e < n else 0.0
        cols["chainage_m"] = np.maximum.accumulate(cols["chainage_m"])  # no 1-ulp reversal at the restart
        cols["speed_kmh"][s:e] = 0.0
    keep = np.ones(n, dtype=bool)
    if d["gap"] is not None:  # a short gap in time_s (lost samples)
        s, length = d["gap"]
        keep[s : s + length] = False
    if d["reverse"]:  # chainage reverses mid-run: a second segment
        mid = n // 2
        cols["chainage_m"][mid:] = cols["chainage_m"][mid] - (cols["chainage_m"][mid:] - cols["chainage_m"][mid])
    out = pa.table({k: v[keep] for k, v in cols.items()}, schema=table.schema)
    run = tmp_path / "dirty.parquet"
    pq.write_table(out, run)
    res = CliRunner().invoke(app, ["analyze", str(run), "-c", CFG_PATH, "-o", str(tmp_path / "o"), "--no-recording"])
    assert res.exit_code == 0, res.output
    results = pq.read_table(tmp_path / "o" / "dirty.results.parquet", columns=["time_s", "segment"])
    assert results.num_rows == out.num_rows
    segment = results.column("segment").to_numpy()
    assert segment.max() == int(d["reverse"])
    events = (tmp_path / "o" / "dirty.events.csv").read_text().splitlines()
    kinds = [line.split(",")[0] for line in events[1:]]
    assert "hard_spot" not in kinds and "contact_loss" not in kinds, events  # no false alarms from dirt
    # one sensor_dropout per run of unreadable rows (NaN bursts, absurd readings) of each laser, as written
    unreadable = [~(np.abs(out.column(name).to_numpy(zero_copy_only=False)) < 1e9) for name in LASERS]
    new_segment = segment[1:] != segment[:-1]  # a run of unreadable rows ends at a segment boundary
    runs = sum(int(m[0]) + np.count_nonzero(m[1:] & (~m[:-1] | new_segment)) for m in unreadable)
    assert kinds.count("sensor_dropout") == runs, (runs, events)
    assert kinds.count("time_gap") == (d["gap"] is not None), events


# ------------------------------------------------------------------ truncated and corrupt files


@given(cut=st.floats(0.0, 0.999), flip=st.one_of(st.none(), st.integers(0, 10**9)))
@settings(max_examples=15)
def test_truncated_or_corrupt_parquet_exits_3(tmp_path, clean_run, cut, flip):
    tmp_path = Path(tempfile.mkdtemp(dir=tmp_path))  # one folder per example
    path, _ = clean_run
    data = bytearray(path.read_bytes())
    if flip is None:
        data = data[: int(cut * len(data))]
    else:
        data[flip % len(data)] ^= 0xA5
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(bytes(data))
    res = CliRunner().invoke(app, ["analyze", str(bad), "-o", str(tmp_path / "o"), "--no-recording"])
    if res.exit_code == 0:  # a flip in bytes nobody reads (padding, statistics) is harmless...
        assert flip is not None
        good = CliRunner().invoke(app, ["analyze", str(path), "-o", str(tmp_path / "g"), "--no-recording"])
        assert good.exit_code == 0
        a = pq.read_table(tmp_path / "o" / "bad.results.parquet")
        b = pq.read_table(tmp_path / "g" / "clean.results.parquet")
        assert a.to_pandas().equals(b.to_pandas())  # ...and must not change a number (NaN where NaN)
    else:
        assert res.exit_code == 3, res.output
        assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.output


# ------------------------------------------------------------------ faults while writing


def test_full_output_directory_leaves_earlier_outputs(tmp_path, clean_run):
    path, _ = clean_run
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN)")
    try:
        tiny = simulate_run(CFG, length_m=4, speed_kmh=160, seed=1)
        tiny_path = tmp_path / "clean.parquet"  # same stem as the big run: a rerun of the same name
        tiny.write(tiny_path)
        ok = CliRunner().invoke(app, ["analyze", str(tiny_path), "-o", str(mnt), "--no-recording"])
        assert ok.exit_code == 0, ok.output
        before = {p.name: p.read_bytes() for p in mnt.iterdir()}
        res = CliRunner().invoke(app, ["analyze", str(path), "-o", str(mnt), "--no-recording"])
        assert res.exit_code == 3, res.output
        assert "No space left" in res.stderr and len(res.stderr.strip().splitlines()) == 1
        assert {p.name: p.read_bytes() for p in mnt.iterdir()} == before  # nothing partial, nothing lost
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_interrupted_run_leaves_no_partial_output(tmp_path, sig, code):
    run = tmp_path / "long.parquet"
    simulate_run(CFG, length_m=8000, speed_kmh=160, seed=2).write(run)  # long enough to outlast the start and 2 s
    before = _sha(run)
    out = tmp_path / "out"
    out.mkdir()
    (out / "long.summary.json").write_text("earlier")
    ocsw = os.path.join(os.path.dirname(sys.executable), "ocsw")
    proc = subprocess.Popen([ocsw, "analyze", str(run), "-o", str(out)], stderr=subprocess.PIPE, text=True)
    # signal once the CLI has installed its SIGTERM handler (on a busy machine that can take longer
    # than a fixed sleep), then 2 s into the analysis
    deadline = time.monotonic() + 60
    while not _catches(proc.pid, signal.SIGTERM) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(2.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.fail("the analysis ended with exit 0: it finished before the signal, or the signal was lost")
    assert proc.returncode == code, err
    assert "interrupted" in err and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["long.summary.json"]  # no partial, no temporary files
    assert (out / "long.summary.json").read_text() == "earlier"
    assert _sha(run) == before


_SIGTERM_AT_A_LAZY_IMPORT = """
import os, signal, sys
import ocs_workbench.cli.main as cli

mode, run, out = sys.argv[1:4]
handler_at_pandas = []

class Finder:  # SIGTERM to ourselves at the first pandas import after the CLI's handler is set
    def find_spec(self, name, path=None, target=None):
        if name.startswith("pandas") and not handler_at_pandas:
            handler_at_pandas.append(signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL)
            if handler_at_pandas[0]:
                os.kill(os.getpid(), signal.SIGTERM)
        return None

sys.meta_path.insert(0, Finder())
if mode == "late":  # as if pandas were first imported after the handler (inside pyarrow's code)
    cli.load_lazy_imports = lambda **_: None
sys.argv = ["ocsw", "analyze", run, "-o", out, "--no-recording"]
try:
    cli.main()
finally:
    sys.stderr.write(f"handler set at the first pandas import: {handler_at_pandas}\\n")
"""


@pytest.mark.parametrize("mode", ["late", "cli"])
def test_sigterm_inside_pyarrows_lazy_import_is_not_lost(tmp_path, clean_run, mode):
    """pyarrow imports pandas on its first conversion to numpy, from compiled code that drops the
    exception of a signal handler: a SIGTERM there let the analysis run on to exit 0. The handler
    now also records the signal and every block re-raises it (``late``: exit 143, no output);
    and ``ocsw analyze`` runs without pandas, so there is no such import at all (``cli``: nothing
    left to lose)."""
    run, _ = clean_run
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", _SIGTERM_AT_A_LAZY_IMPORT, mode, str(run), str(out)],
                          capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    if mode == "late":
        assert "handler set at the first pandas import: [True]" in proc.stderr, proc.stderr[-2000:]
        assert proc.returncode == 143, (proc.returncode, proc.stderr[-2000:])
        assert "interrupted" in proc.stderr and "Traceback" not in proc.stderr
        assert not out.exists() or not list(out.iterdir())
    else:
        assert "handler set at the first pandas import: []" in proc.stderr, proc.stderr[-2000:]
        assert proc.returncode == 0


def test_a_hard_spot_just_before_a_time_gap_is_found_once_where_it_is(tmp_path, default_config):
    """25 ms of rows lost 2 m after a 900 N impact: the spot at its chainage, no second one after
    the gap (the fit's inertia loads near a gap were used to fill the lasers for the
    acceleration, which moved the spot 1.2 m and made a false one at 201.6 m)."""
    sim = simulate_run(default_config, length_m=400, speed_kmh=160, seed=5, hard_spots=[(198.0, 900.0, 0.006)],
                       contact_losses=[], dropouts=False, spikes=False)  # fmt: skip
    sim.write(tmp_path / "run.parquet")
    table = pq.read_table(tmp_path / "run.parquet")
    i = int(np.searchsorted(table.column("chainage_m").to_numpy(), 200.0))
    keep = np.ones(table.num_rows, dtype=bool)
    keep[i : i + 125] = False  # 25 ms at 5 kHz
    pq.write_table(table.filter(pa.array(keep)), tmp_path / "gap.parquet")
    res = CliRunner().invoke(
        app, ["analyze", str(tmp_path / "gap.parquet"), "-o", str(tmp_path / "o"), "--no-recording"]
    )
    assert res.exit_code == 0, res.output
    events = pd.read_csv(tmp_path / "o" / "gap.events.csv")
    spots = events[events.kind == "hard_spot"]
    assert len(spots) == 1, spots
    assert abs(spots.chainage_peak_m.iloc[0] - 198.0) < 0.6
