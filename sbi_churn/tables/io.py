"""Reading and writing tables as CSV or Parquet, validated on the way in.

Writers round-trip exactly: ``read_table(write_table(df, path))`` equals ``df`` value for value
and dtype for dtype (floats are written with the shortest representation that reads back to the
same double, and read back with an exact float parser).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .errors import TableError
from .schema import TableKind, detect_kind
from .validation import validate

__all__ = ["read_features", "read_human", "read_runs", "read_table", "write_table"]

_SUFFIXES = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}
# pandas >= 3 parses floats exactly by default and deprecates the option; older pandas needs it.
_CSV_FLOATS = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


def _format(path: Path) -> str:
    fmt = _SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise TableError(
            f"unknown file type {path.suffix or '(no suffix)'!r}",
            source=str(path),
            expected="a .csv or .parquet file",
        )
    return fmt


def read_raw(path: str | Path) -> pd.DataFrame:
    """Read a CSV or Parquet file into a DataFrame without validating it."""
    path = Path(path)
    fmt = _format(path)
    if not path.is_file():
        raise TableError(
            "no such file", source=str(path), expected="an existing .csv or .parquet file"
        )
    try:
        if fmt == "csv":
            return _check_delimiter(pd.read_csv(path, skipinitialspace=True, **_CSV_FLOATS), path)
        return pd.read_parquet(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TableError(
            f"could not be read as {fmt.upper()} ({first_line})",
            source=str(path),
            expected=f"a well-formed {fmt.upper()} file",
        ) from exc
    except Exception as exc:  # pyarrow raises its own types for corrupt Parquet files
        if type(exc).__module__.startswith("pyarrow"):
            raise TableError(
                f"could not be read as Parquet ({exc})",
                source=str(path),
                expected="a well-formed Parquet file",
            ) from exc
        raise


def _check_delimiter(df: pd.DataFrame, path: Path) -> pd.DataFrame:
    """``df``, unless its one column is a whole header separated by something else than commas.

    Spreadsheets in many locales save "CSV" with semicolons; read as commas, the header becomes
    one column named ``level;pass_rate;...``, and the contract would only say ``level`` is
    missing.
    """
    if len(df.columns) == 1:
        header = str(df.columns[0])
        for separator, name in ((";", "semicolons"), ("\t", "tabs")):
            if separator in header:
                raise TableError(
                    f"the header {header!r} is separated by {name}, not commas",
                    source=str(path),
                    expected="comma-separated values (from a spreadsheet: save as "
                    "'CSV UTF-8 (comma delimited)')",
                )
    return df


def read_table(
    path: str | Path, kind: TableKind | None = None, *, n_levels: int | None = None
) -> tuple[TableKind, pd.DataFrame]:
    """Read and validate a table; return its kind (given or detected) and the table."""
    df = read_raw(path)
    kind = kind or detect_kind(list(df.columns))
    table = validate(df, kind, source=str(path), n_levels=n_levels)
    table.attrs["source"] = str(path)  # later errors about this table can name its file
    return kind, table


def read_runs(path: str | Path, *, n_levels: int | None = None) -> pd.DataFrame:
    """Read and validate a Runs table from CSV or Parquet."""
    return read_table(path, "runs", n_levels=n_levels)[1]


def read_human(path: str | Path, *, n_levels: int | None = None) -> pd.DataFrame:
    """Read and validate a Human table from CSV or Parquet."""
    return read_table(path, "human", n_levels=n_levels)[1]


def read_features(path: str | Path, *, n_levels: int | None = None) -> pd.DataFrame:
    """Read and validate a Features table from CSV or Parquet."""
    return read_table(path, "features", n_levels=n_levels)[1]


def write_table(df: pd.DataFrame, path: str | Path) -> Path:
    """Write a table as CSV or Parquet (by suffix), atomically: a crash leaves the old file."""
    path = Path(path)
    fmt = _format(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    if fmt == "csv":
        df.to_csv(tmp, index=False)
    else:
        df.to_parquet(tmp, index=False)
    tmp.replace(path)
    return path
