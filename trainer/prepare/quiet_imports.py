"""mediapipe 0.10.21's bindings were built against protobuf 4: at import they look up
`MessageFactory.GetPrototype`, which protobuf 5+ removed, and print the caught error as a stray
`AttributeError: 'MessageFactory' object has no attribute 'GetPrototype'` line on stderr (the
bindings then work without that fast path). `install()` drops exactly that line, whoever imports
mediapipe first; everything else the import writes to stderr passes through unchanged."""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import io
import sys

BINDINGS = "mediapipe.python._framework_bindings"
STRAY_LINE = "AttributeError: 'MessageFactory' object has no attribute 'GetPrototype'"


@contextlib.contextmanager
def without_stderr_line(line: str):
    """Collect what Python code writes to sys.stderr meanwhile; write it back without `line`."""
    buffer, real = io.StringIO(), sys.stderr
    sys.stderr = buffer
    try:
        yield
    finally:
        sys.stderr = real
        kept = [s for s in buffer.getvalue().splitlines(keepends=True) if s.rstrip("\n") != line]
        if kept:
            real.write("".join(kept))


class _QuietLoader(importlib.abc.Loader):
    def __init__(self, loader):
        self.loader = loader

    def create_module(self, spec):
        with without_stderr_line(STRAY_LINE):
            return self.loader.create_module(spec)

    def exec_module(self, module):
        with without_stderr_line(STRAY_LINE):
            self.loader.exec_module(module)


class _QuietBindingsFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != BINDINGS:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path, target)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


def install() -> None:
    """Idempotent; a no-op once the bindings are loaded."""
    if BINDINGS in sys.modules or any(isinstance(f, _QuietBindingsFinder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _QuietBindingsFinder())
