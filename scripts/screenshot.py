"""Screenshot of a recording in a headless Rerun viewer.

Usage: python scripts/screenshot.py RUN.rrd OUT.png [--time S | --chainage M] [--max-size PX] [--colors N]

Spawns ``rerun --headless`` (the viewer binary of the installed rerun-sdk; it needs a Vulkan
driver: a GPU, or Mesa's software rasterizer ``lavapipe`` from the Debian packages ``libvulkan1``
and ``mesa-vulkan-drivers``), opens the file with its blueprint, moves the time cursor (by default
to the peak of the recording's first alarm in the text log, else the middle of the run), waits for
the views to settle and saves a PNG, scaled to ``--max-size`` and palette-quantized to stay small.
Prints any view that reports a visualization problem.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

import rerun as rr
from rerun.experimental import ViewerClient


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _viewer_binary() -> str:
    """The ``rerun`` executable beside this interpreter (a venv's bin/), else the one on PATH."""
    here = Path(sys.executable).parent / "rerun"
    found = str(here) if here.exists() else shutil.which("rerun")
    if not found:
        raise SystemExit("screenshot: no 'rerun' executable found (install rerun-sdk)")
    return found


def first_alarm_time_s(path: Path) -> float | None:
    """Peak time (s) of the first row of ``log/alarms`` in the recording, if any."""
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path == "/log/alarms" and not chunk.is_static:
            times = chunk.to_record_batch().column("time").cast("int64").to_pylist()
            return min(times) / 1e9 if times else None
    return None


def _time_range(path: Path) -> tuple[int, int] | None:
    lo = hi = None
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.is_static or "time" not in chunk.timeline_names:
            continue
        col = chunk.to_record_batch().column("time").cast("int64").to_numpy()
        if len(col):
            lo = int(col.min()) if lo is None else min(lo, int(col.min()))
            hi = int(col.max()) if hi is None else max(hi, int(col.max()))
    return None if lo is None else (lo, hi)


def take(
    rrd: Path, out: Path, *, time_s: float | None, chainage_m: float | None, max_size: int, colors: int, settle_s: float
) -> None:
    """Open ``rrd`` in a headless viewer, set the cursor, and write the screenshot to ``out``."""
    os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.mkdtemp(prefix="xdg-"))
    if time_s is None and chainage_m is None:
        time_s = first_alarm_time_s(rrd)
        if time_s is None:
            span = _time_range(rrd)
            time_s = 0.0 if span is None else (span[0] + span[1]) / 2e9
    port = _free_port()
    viewer = ViewerClient.spawn(headless=True, port=port, hide_welcome_screen=True, executable_path=_viewer_binary())
    try:
        viewer.open(str(rrd.resolve()))
        deadline = time.monotonic() + 60.0
        while viewer.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.5)
        if chainage_m is not None:
            viewer.set_time("chainage", sequence=round(chainage_m * 1000), play_state="paused")
        else:
            viewer.set_time("time", duration=float(time_s), play_state="paused")
        time.sleep(settle_s)
        viewer.take_screenshot(max_size=max_size)  # the first paint after a cursor move can lag
        time.sleep(settle_s)
        png = viewer.take_screenshot(max_size=max_size)
        for view in viewer.get_state().views:
            for report in view.reports:
                print(f"screenshot: view '{view.name}': {report}", file=sys.stderr)
    finally:
        viewer.quit()
    if colors:
        from PIL import Image

        img = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
        buf = io.BytesIO()
        img.save(buf, format="PNG", optimize=True)
        png = buf.getvalue()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)
    print(f"screenshot: {out} ({len(png) / 1000:.0f} kB)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rrd", type=Path)
    ap.add_argument("out", type=Path)
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--time", type=float, default=None, help="Cursor on the time timeline, s.")
    where.add_argument("--chainage", type=float, default=None, help="Cursor on the chainage timeline, m.")
    ap.add_argument("--max-size", type=int, default=1600, help="Longest side of the PNG, px.")
    ap.add_argument("--colors", type=int, default=128, help="Palette size (0: keep true colour).")
    ap.add_argument("--settle-s", type=float, default=3.0, help="Wait after moving the cursor, s.")
    args = ap.parse_args(argv)
    if not args.rrd.is_file():
        ap.error(f"{args.rrd}: no such file")
    take(args.rrd, args.out, time_s=args.time, chainage_m=args.chainage, max_size=args.max_size,
         colors=args.colors, settle_s=args.settle_s)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
