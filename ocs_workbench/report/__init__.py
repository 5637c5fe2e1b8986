"""``ocsw report``: an offline HTML report (plus JSON) over analysed runs, read back as
:class:`~ocs_workbench.io.outputs.AnalysedRun`.

- :mod:`.build` — the report's content (:func:`build_report`) and the files (:func:`write_report`);
- :mod:`.data` — one bounded-memory pass over ``results.parquet`` (envelopes, stagger profile);
- :mod:`.html`, :mod:`.plots` — the HTML page and its inline-SVG plots.
"""

from .build import REPORT_VERSION, build_report, json_path_for, report_json, write_report
from .data import STATISTICS, Binned, ranked_events, scan_results

__all__ = [
    "REPORT_VERSION", "STATISTICS", "Binned", "build_report", "json_path_for", "ranked_events", "report_json",
    "scan_results", "write_report",
]  # fmt: skip
