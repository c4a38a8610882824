"""Tables and files: the Runs, Human and Features schemas, validators, readers, writers, errors."""

from . import schema, validation
from .schema import *  # noqa: F403 (the package's names are schema's and validation's)
from .validation import *  # noqa: F403

__all__ = [*schema.__all__, *validation.__all__]
