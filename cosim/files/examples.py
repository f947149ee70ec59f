"""The bundled system and study files, and the one resolver of their names.

``EXAMPLES`` holds the system files (``cosim examples`` lists them), ``STUDIES`` the
study files, one per plant, that name them, ``CAMPAIGNS`` the campaign files.
``resolve`` turns a path, or a bundled file's name (a bare name, with or without
.toml), into a file; every command that takes a system or a campaign takes it through
here.
"""
from pathlib import Path

from . import ssp
from . import system as systems

EXAMPLES = Path(__file__).resolve().parent / "examples"
STUDIES = EXAMPLES / "studies"
CAMPAIGNS = EXAMPLES / "campaigns"


def resolve(name, folder=EXAMPLES, what="System file", error=systems.SystemFileError):
    """The file ``name`` (a path), else the bundled file of that bare name in ``folder``
    (with or without .toml); ``error`` names the bundled ones otherwise."""
    path = Path(name)
    if path.is_file():
        return path
    bundled = folder / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    if len(path.parts) == 1 and bundled.is_file():
        return bundled
    raise error(f"{what} not found: {name}. Bundled: "
                f"{', '.join(p.stem for p in sorted(folder.glob('*.toml')))}.")


def resolve_system(name):
    """A system file's path, or a bundled example's name (``resolve``)."""
    return resolve(name)


def load_system(path):
    """A system file (TOML) or an SSP package (.ssp, ``cosim.files.ssp``), loaded as a System."""
    return ssp.load_package(path) if Path(path).suffix == ".ssp" else systems.load_system_file(path)
