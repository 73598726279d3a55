"""Errors a command reports as one clear line (and a non-zero exit) instead of a traceback."""


class PdgsError(Exception):
    """A user-facing failure: bad input, a missing driver, an unreadable file."""


class FormatError(PdgsError, ValueError):
    """A file that does not follow its documented format."""


def exit_code_of(prog: str, fn, *args, **kwargs) -> int:
    """Run fn; a PdgsError or an OSError becomes one `prog: error: ...` line on stderr and exit 2."""
    import sys

    try:
        fn(*args, **kwargs)
    except PdgsError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{prog}: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0
