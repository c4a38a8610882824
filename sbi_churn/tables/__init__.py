"""Tables and files: the Runs, Human and Features schemas, their readers and writers, errors."""

from . import schema
from .schema import *  # noqa: F403 (the package's names are schema's)

__all__ = list(schema.__all__)
