"""Finding the project's compiled libraries: the master's stepping loop
(``cosim/master/native``) and the trace reader's chunk scanner (``traces/native``), which
``pip install .`` builds into their packages and ctypes loads.  Here, the lowest
layer, so that both packages find them the same way."""
import os
from pathlib import Path

#: How a shared library's file name ends, by platform.
SUFFIXES = (".so", ".dylib", ".dll")


def find(environment_variable, module_file, stem):
    """The path of library ``stem``: the file ``environment_variable`` names (a library
    built by hand), else ``stem`` + a suffix beside ``module_file`` (the loading
    module's ``__file__``), else None where it is not built."""
    named = os.environ.get(environment_variable)
    if named:
        return named
    here = Path(module_file).resolve().parent
    return next((p for p in (here / f"{stem}{s}" for s in SUFFIXES) if p.is_file()), None)
