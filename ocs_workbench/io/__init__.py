"""The only package that reads and writes files (Parquet, CSV, JSON): see docs/architecture.md."""

import sys


class _WithoutPandas:
    """A meta-path finder that says pandas is not installed (see :func:`load_lazy_imports`)."""

    def find_spec(self, name: str, path: object = None, target: object = None) -> None:
        if name == "pandas" or name.startswith("pandas."):
            raise ModuleNotFoundError(f"No module named {name!r} (this process runs without pandas)", name=name)


def load_lazy_imports(*, without_pandas: bool = False) -> None:
    """Import now what pyarrow imports on its first conversion to numpy (pandas, and pyarrow's
    pandas layer). A signal handler's exception raised during that lazy import, inside pyarrow's
    compiled code, is lost: a SIGTERM then let the analysis run on and end with exit 0. The CLI
    calls this before it installs its SIGTERM handler, for the commands that read files.

    ``without_pandas``: have pandas look absent instead (a meta-path finder that refuses it), so
    pyarrow never imports it (0.2-0.3 s of a start, and nothing left to import lazily). Only for
    a process that is one ``ocsw analyze``: the workbench, rerun and pyarrow's conversions of
    numeric columns do not use pandas; pyarrow's pandas checks then answer "not pandas".
    """
    if without_pandas and "pandas" not in sys.modules:
        sys.meta_path.insert(0, _WithoutPandas())
    import pyarrow as pa

    pa.array([0.0]).to_numpy(zero_copy_only=False)
