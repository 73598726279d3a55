"""Errors a command reports as one clear line (and a non-zero exit) instead of a traceback."""


class PdgsError(Exception):
    """A user-facing failure: bad input, a missing driver, an unreadable file."""


class FormatError(PdgsError, ValueError):
    """A file that does not follow its documented format."""
