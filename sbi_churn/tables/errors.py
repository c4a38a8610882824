"""The package's exceptions: one type per kind of problem a user can fix.

Every message is one line, written for a person: what was wrong, where, and what to do.
"""

from __future__ import annotations

__all__ = ["MissingExtraError", "NotFittedError", "SbiChurnError", "SbiChurnWarning", "TableError"]


class SbiChurnError(Exception):
    """Base class of every error this package raises on purpose."""


class SbiChurnWarning(UserWarning):
    """Base class of the package's warnings: a result is usable, but a person should know
    what was done to get it (a feature left out, a chain rerun). The CLI prints each as one
    ``Warning:`` line."""


class TableError(SbiChurnError, ValueError):
    """A Runs, Human or Features table breaks its contract.

    Parameters
    ----------
    problem:
        What is wrong, e.g. ``"value 1.2 is outside [0, 1]"``.
    source:
        The file (or ``"<DataFrame>"``) the table came from.
    row:
        1-based data row (header excluded) where the problem is, if it is in one row.
    level:
        The level of that row, when known.
    column:
        The column the problem is in.
    expected:
        What a valid table has there.
    """

    def __init__(
        self,
        problem: str,
        *,
        source: str = "<DataFrame>",
        row: int | None = None,
        level: int | None = None,
        column: str | None = None,
        expected: str | None = None,
    ) -> None:
        self.problem = problem
        self.source = source
        self.row = row
        self.level = level
        self.column = column
        self.expected = expected
        where = [str(source)]
        if row is not None:
            where.append(f"row {row}" + (f" (level {level})" if level is not None else ""))
        elif level is not None:
            where.append(f"level {level}")
        if column is not None:
            where.append(f"column '{column}'")
        message = ", ".join(where) + f": {problem}"
        if expected:
            message += f"; expected {expected}"
        super().__init__(message + ".")


class MissingExtraError(SbiChurnError, ImportError):
    """An optional dependency is not installed; the message names the extra to install."""

    def __init__(self, package: str, extra: str, purpose: str) -> None:
        self.package = package
        self.extra = extra
        super().__init__(
            f"{purpose} needs the optional package '{package}', which is not installed; "
            f"install it with: pip install 'sbi-churn[{extra}]'"
        )


class NotFittedError(SbiChurnError, RuntimeError):
    """A predictor was asked to predict before ``fit`` was called."""

    def __init__(self, estimator: object) -> None:
        name = type(estimator).__name__
        super().__init__(
            f"This {name} is not fitted yet; call {name}.fit(features, human) before predict()."
        )


def require(package: str, extra: str, purpose: str):
    """Import an optional dependency or raise :class:`MissingExtraError` naming its extra."""
    import importlib

    try:
        return importlib.import_module(package)
    except ImportError as exc:  # pragma: no cover - exercised where the extra is absent
        raise MissingExtraError(package, extra, purpose) from exc
