"""Typed errors. Every message names the file, field or key and what was expected, on one line."""


class HitchviewError(Exception):
    """Base class: the CLI prints these as one line and exits non-zero."""


class ConfigError(HitchviewError):
    """A configuration file is invalid: the message names the file and the field."""


class DecodeError(HitchviewError):
    """A message payload or CAN frame could not be decoded (dropped and counted, never fatal)."""


class CanInputError(HitchviewError):
    """A CAN interface could not be opened or a log file could not be read (the message names it)."""
