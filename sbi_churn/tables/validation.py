"""Validators of the Runs, Human and Features tables (:mod:`sbi_churn.tables.schema`).

Every table enters the package through :func:`validate_runs`, :func:`validate_human` or
:func:`validate_features` (the readers in :mod:`sbi_churn.tables.io` call them). A validator
returns a copy with canonical dtypes and raises :class:`~sbi_churn.tables.errors.TableError` at
the first violation, naming the source, the row, the level and the column. Nothing is dropped,
clipped or rounded: a lossless conversion (``3.0`` to ``3``, ``"true"`` to ``True``) is the most
a validator does to a value.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

from .errors import TableError
from .schema import (
    FEATURES,
    HUMAN,
    RUNS,
    SCHEMAS,
    Column,
    Schema,
    TableKind,
    ValueKind,
    detect_kind,
    fmt_number,
)

__all__ = ["validate", "validate_features", "validate_human", "validate_runs"]


def validate(
    df: pd.DataFrame,
    kind: TableKind | None = None,
    *,
    source: str = "<DataFrame>",
    n_levels: int | None = None,
) -> pd.DataFrame:
    """Validate a table of the given (or detected) kind; see the kind-specific validators."""
    kind = kind or detect_kind(list(df.columns))
    if kind not in SCHEMAS:
        raise TableError(
            f"unknown table kind {kind!r}", source=source, expected="runs, human or features"
        )
    return _validate(df, SCHEMAS[kind], source=source, n_levels=n_levels)


def validate_runs(
    df: pd.DataFrame, *, source: str = "<DataFrame>", n_levels: int | None = None
) -> pd.DataFrame:
    """Validate a Runs table and return it with canonical dtypes.

    ``n_levels``, when given, is the length of the level sequence: levels beyond it are errors.
    """
    return _validate(df, RUNS, source=source, n_levels=n_levels)


def validate_human(
    df: pd.DataFrame, *, source: str = "<DataFrame>", n_levels: int | None = None
) -> pd.DataFrame:
    """Validate a Human table (``level``, ``pass_rate``, ``churn_rate``, optional ``players``)."""
    return _validate(df, HUMAN, source=source, n_levels=n_levels)


def validate_features(
    df: pd.DataFrame, *, source: str = "<DataFrame>", n_levels: int | None = None
) -> pd.DataFrame:
    """Validate a Features table: ``level`` plus at least one finite float feature column."""
    return _validate(df, FEATURES, source=source, n_levels=n_levels)


# The checks, in the order a person would want to hear about problems.


def _validate(
    df: pd.DataFrame, schema: Schema, *, source: str, n_levels: int | None
) -> pd.DataFrame:
    if not isinstance(df, pd.DataFrame):
        raise TableError(
            f"got {type(df).__name__}, not a table", source=source, expected="a pandas DataFrame"
        )
    if df.empty or len(df) == 0:
        raise TableError(
            f"the {schema.kind} table is empty", source=source, expected="at least one row"
        )
    looks_like = detect_kind([str(c) for c in df.columns])
    if looks_like != schema.kind and looks_like != "features":
        hint = {"runs": "run `sbi-churn features` on it first"}.get(looks_like, "")
        raise TableError(
            f"this looks like a {looks_like} table, not a {schema.kind} table"
            + (f"; {hint}" if hint else ""),
            source=source,
            expected=f"a {schema.kind} table with columns "
            + ", ".join(c.name for c in schema.columns if c.required),
        )
    _check_columns(df, schema, source)
    out = df.reset_index(drop=True).copy()
    levels = out["level"] if "level" in out else None
    columns = [c for c in schema.columns if c.name in out.columns]
    if schema.extra_kind is not None:
        columns += [
            Column(str(name), schema.extra_kind)
            for name in out.columns
            if name not in schema.column_names
        ]
    for column in columns:
        out[column.name] = _coerce(out[column.name], column, source, levels)
        levels = out["level"]
    for left, right in schema.rules:
        bad = np.flatnonzero(out[left].to_numpy() > out[right].to_numpy())
        if bad.size:
            i = int(bad[0])
            raise TableError(
                f"{left} = {out[left].iat[i]} exceeds {right} = {out[right].iat[i]}",
                source=source,
                row=i + 1,
                level=int(out["level"].iat[i]),
                column=left,
                expected=f"{left} <= {right}",
            )
    if n_levels is not None:
        bad = np.flatnonzero(out["level"].to_numpy() > n_levels)
        if bad.size:
            i = int(bad[0])
            raise TableError(
                f"level {out['level'].iat[i]} does not exist in a sequence of {n_levels} levels",
                source=source,
                row=i + 1,
                column="level",
                expected=f"levels in 1..{n_levels}",
            )
    duplicated = np.flatnonzero(out.duplicated(list(schema.key), keep="first").to_numpy())
    if duplicated.size:
        i = int(duplicated[0])
        key = ", ".join(f"{k}={out[k].iat[i]}" for k in schema.key)
        first = int(
            np.flatnonzero((out[list(schema.key)] == out.loc[i, list(schema.key)]).all(axis=1))[0]
        )
        raise TableError(
            f"duplicate key ({key}), first seen at row {first + 1}",
            source=source,
            row=i + 1,
            level=int(out["level"].iat[i]),
            column=", ".join(schema.key),
            expected=f"one row per ({', '.join(schema.key)})",
        )
    return out


def _check_columns(df: pd.DataFrame, schema: Schema, source: str) -> None:
    names = [str(c) for c in df.columns]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise TableError(
            f"column {twice[0]!r} appears more than once",
            source=source,
            column=twice[0],
            expected="unique column names",
        )
    missing = [c.name for c in schema.columns if c.required and c.name not in names]
    if missing:
        raise TableError(
            f"missing required column{'s' if len(missing) > 1 else ''} "
            + ", ".join(repr(m) for m in missing),
            source=source,
            column=missing[0],
            expected=f"a {schema.kind} table with columns "
            + ", ".join(c.name for c in schema.columns if c.required),
        )
    if not schema.open_columns:
        extra = [n for n in names if n not in schema.column_names]
        if extra:
            raise TableError(
                f"unexpected column {extra[0]!r}",
                source=source,
                column=extra[0],
                expected="only the columns " + ", ".join(schema.column_names),
            )
    if schema.extra_kind is not None and len(names) < 2:
        raise TableError(
            "no feature columns", source=source, expected="'level' and at least one feature column"
        )


_TRUE = {"true", "1", "yes"}
_FALSE = {"false", "0", "no"}


def _coerce(values: pd.Series, column: Column, source: str, levels: pd.Series | None) -> pd.Series:
    """Return ``values`` in the column's canonical dtype, or raise at the first bad row."""

    def fail(i: int, problem: str) -> TableError:
        level = None
        if levels is not None and column.name != "level":
            raw = levels.iat[i]
            if isinstance(raw, (int, np.integer)) or (isinstance(raw, float) and raw.is_integer()):
                level = int(raw)
        return TableError(
            problem,
            source=source,
            row=i + 1,
            level=level,
            column=column.name,
            expected=column.describe(),
        )

    missing = np.flatnonzero(values.isna().to_numpy())
    if missing.size:
        raise fail(int(missing[0]), "missing value (NaN or empty)")

    converters: dict[str, Callable[[object], object]] = {
        "int": _to_int,
        "float": _to_float,
        "bool": _to_bool,
        "str": _to_str,
    }
    convert = converters[column.kind]
    dtype = {"int": "int64", "float": "float64", "bool": "bool", "str": "str"}[column.kind]
    fast = _fast_path(values, column.kind)
    if fast is not None:
        converted = fast
    else:
        items = []
        for i, raw in enumerate(values.to_numpy(dtype=object)):
            value = convert(raw)
            if value is None:
                raise fail(i, f"value {raw!r} is not {column.kind_text}")
            items.append(value)
        converted = pd.Series(items, index=values.index, dtype=dtype, name=values.name)

    if column.kind == "float":
        bad = np.flatnonzero(~np.isfinite(converted.to_numpy()))
        if bad.size:
            raise fail(int(bad[0]), f"value {converted.iat[int(bad[0])]} is not finite")
    if column.kind in ("int", "float"):
        arr = converted.to_numpy()
        if column.low is not None:
            bad = np.flatnonzero(arr < column.low)
            if bad.size:
                value, limit = fmt_number(arr[bad[0]]), fmt_number(column.low)
                raise fail(int(bad[0]), f"value {value} is below {limit}")
        if column.high is not None:
            bad = np.flatnonzero(arr > column.high)
            if bad.size:
                value, limit = fmt_number(arr[bad[0]]), fmt_number(column.high)
                raise fail(int(bad[0]), f"value {value} is above {limit}")
    if column.kind == "str":
        empty = np.flatnonzero(converted.str.strip().to_numpy() == "")
        if empty.size:
            raise fail(int(empty[0]), "empty text")
    return converted


def _fast_path(values: pd.Series, kind: ValueKind) -> pd.Series | None:
    """Vectorised conversion for the common, already-correct dtypes."""
    dtype = values.dtype
    if (
        kind == "int"
        and pd.api.types.is_integer_dtype(dtype)
        and not pd.api.types.is_bool_dtype(dtype)
    ):
        return values.astype("int64")
    if kind == "float" and (
        pd.api.types.is_float_dtype(dtype)
        or (pd.api.types.is_integer_dtype(dtype) and not pd.api.types.is_bool_dtype(dtype))
    ):
        return values.astype("float64")
    if kind == "bool" and pd.api.types.is_bool_dtype(dtype):
        return values.astype("bool")
    return None


def _to_int(raw: object) -> int | None:
    if isinstance(raw, (bool, np.bool_)):
        return None
    if isinstance(raw, (int, np.integer)):
        return int(raw)
    if isinstance(raw, (float, np.floating)):
        return int(raw) if float(raw).is_integer() else None
    return _parsed(raw, int)


def _to_float(raw: object) -> float | None:
    if isinstance(raw, (bool, np.bool_)):
        return None
    if isinstance(raw, (int, float, np.integer, np.floating)):
        return float(raw)
    return _parsed(raw, float)


def _parsed(raw: object, convert):
    """``convert(raw)`` of a text cell (surrounding blanks ignored), else ``None``."""
    if isinstance(raw, str):
        try:
            return convert(raw.strip())
        except ValueError:
            return None
    return None


def _to_bool(raw: object) -> bool | None:
    if isinstance(raw, (bool, np.bool_)):
        return bool(raw)
    if isinstance(raw, (int, np.integer)) and int(raw) in (0, 1):
        return bool(raw)
    if isinstance(raw, (float, np.floating)) and float(raw) in (0.0, 1.0):
        return bool(raw)
    if isinstance(raw, str):
        text = raw.strip().lower()
        if text in _TRUE:
            return True
        if text in _FALSE:
            return False
    return None


def _to_str(raw: object) -> str | None:
    return raw if isinstance(raw, str) else None
