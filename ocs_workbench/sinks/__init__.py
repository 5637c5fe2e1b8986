"""Writers of one analysed run's outputs: the results Parquet (:class:`~.outputs.ResultsSink`, a
block sink), ``events.csv`` and ``summary.json`` (:mod:`.files`). The recording's sink is in
:mod:`ocs_workbench.recording`; reading outputs back is :mod:`ocs_workbench.io.outputs`."""
