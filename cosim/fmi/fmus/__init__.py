"""The plant FMUs built from ``fmu/`` and installed with the package.

``pip install .`` compiles the C sources in ``fmu/`` and puts ``TwoBarLinkage.fmu``
and ``TwoMass.fmu`` (FMI 2.0) and their FMI 3.0 builds ``TwoBarLinkage3.fmu`` and
``TwoMass3.fmu`` next to this file.  Set ``LINKAGE_COSIM_FMU_DIR`` to use FMUs
from another folder, e.g. a plain ``cmake -S fmu -B build`` build (``build/fmus``).
"""
import os
from pathlib import Path

from traces.files import protect_folder

_PACKAGED = Path(__file__).resolve().parent


def folder():
    """Return the folder the FMUs are taken from (a ``Path``); no output goes into it."""
    override = os.environ.get("LINKAGE_COSIM_FMU_DIR")
    chosen = Path(override) if override else _PACKAGED
    protect_folder(chosen)
    return chosen


def names():
    """Return the model names of the available FMUs, sorted."""
    return sorted(p.stem for p in folder().glob("*.fmu"))


def path(name):
    """Return the path of the FMU of model ``name``, e.g. ``path("TwoBarLinkage")``.

    Raises
    ------
    FileNotFoundError
        If there is no such FMU; the message lists the available ones.
    """
    candidate = folder() / f"{name}.fmu"
    if candidate.is_file():
        return candidate
    available = ", ".join(names()) or "none"
    raise FileNotFoundError(
        f"No FMU named '{name}' in {folder()} (available: {available}). The FMUs are "
        "built by `pip install .` from the project folder; for a CMake build, set "
        "LINKAGE_COSIM_FMU_DIR to its 'fmus' folder.")
