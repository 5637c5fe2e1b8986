"""The Rerun recording ``<stem>.rrd``: the only package that imports rerun.

- :mod:`.entities` — the one table of entities: path, archetype, rate;
- :mod:`.sink` — :class:`RecordingSink` (a block sink) and :func:`write_recording`;
- :mod:`.writer` — :class:`RecordingWriter`: what is sent when, as whole columns;
- :mod:`.columns` — timelines, strict mode, component batches;
- :mod:`.layout` — blueprint, static styles, plan view;
- :mod:`.data`, :mod:`.cells` — what the recording shows of the rows and at which rate (numpy);
- :mod:`.windows` — the full-rate rows around alarm candidates while a run streams.
"""

from .data import RecordingBlock, RecordingHeader, RecordingOptions
from .sink import RecordingSink, write_recording
from .writer import RecordingWriter

__all__ = [
    "RecordingBlock", "RecordingHeader", "RecordingOptions", "RecordingSink", "RecordingWriter", "write_recording",
]  # fmt: skip
