"""The only package that reads and writes files (Parquet, CSV, JSON): see docs/architecture.md."""


def load_lazy_imports() -> None:
    """Import now what pyarrow imports on its first conversion to numpy (pandas, and pyarrow's
    pandas layer). A signal handler's exception raised during that lazy import, inside pyarrow's
    compiled code, is lost: a SIGTERM then let the analysis run on and end with exit 0. The CLI
    calls this before it installs its SIGTERM handler, for the commands that read files."""
    import pyarrow as pa

    pa.array([0.0]).to_numpy(zero_copy_only=False)
