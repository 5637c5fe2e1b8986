"""``ocsw compare``: a regression report between two analysed runs of the same line, read back as
:class:`~ocs_workbench.io.outputs.AnalysedRun`.

- :mod:`.run` — :func:`compare_runs` / :func:`compare_files`: the checks and the verdict;
- :mod:`.align` — chainage alignment (by masts), the stagger profile, matching events;
- :mod:`.rules` — levels, tolerances, section/span statistics;
- :mod:`.output` — the table, JSON and JUnit XML.
"""

from .run import *  # noqa: F403 - the public names of .run
from .run import __all__ as __all__
