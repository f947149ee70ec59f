"""Reading zip archives (FMUs, SSP packages) from other tools without trusting them.

Every member is checked before anything is read or written: its name stays inside the
archive (no absolute path, drive, ``..`` or backslash) and its declared size is within a
limit; the zip reader then stops at the declared size and checks the CRC, so a member
cannot grow while it is read. Extraction goes only into a fresh temporary folder.

Limits (bytes):

- ``TEXT_LIMIT`` = 64 MiB: an XML member read into memory (an SSD, an SSV, a model
  description);
- ``MEMBER_LIMIT`` = 1 GiB: any other member (an FMU inside an SSP, a binary);
- ``TOTAL_LIMIT`` = 4 GiB: all members of one archive together.
"""
import re
import shutil
import zipfile
import zlib
from pathlib import PurePosixPath

TEXT_LIMIT = 64 * 2**20
MEMBER_LIMIT = 2**30
TOTAL_LIMIT = 4 * 2**30
_DRIVE = re.compile(r"^[A-Za-z]:")


class ArchiveError(ValueError):
    """An archive that cannot be read safely; the message names the file and the member."""


def _mib(n):
    return f"{n / 2**20:.0f} MiB" if n >= 2**20 else f"{n} bytes"


def check(path, archive):
    """Check every member of the open ``archive`` (a ZipFile) of the file ``path``; raise
    ArchiveError naming the first bad one."""
    total = 0
    for info in archive.infolist():
        name = info.filename
        parts = PurePosixPath(name).parts
        if (name.startswith("/") or "\\" in name or _DRIVE.match(name) or ".." in parts
                or "\0" in name):
            raise ArchiveError(f"{path}: member {name!r} is not a path inside the archive "
                               f"(absolute, a drive, '..' or a backslash); refused.")
        if info.file_size > MEMBER_LIMIT:
            raise ArchiveError(f"{path}: member {name} declares {_mib(info.file_size)}, more "
                               f"than the {_mib(MEMBER_LIMIT)} a member may have; refused.")
        total += info.file_size
    if total > TOTAL_LIMIT:
        raise ArchiveError(f"{path}: its members declare {_mib(total)} together, more than "
                           f"the {_mib(TOTAL_LIMIT)} an archive may hold; refused.")


def read_text(path, archive, member, limit=None):
    """The bytes of ``member``, whose declared size must be at most ``limit`` (default
    ``TEXT_LIMIT``)."""
    limit = TEXT_LIMIT if limit is None else limit
    size = archive.getinfo(member).file_size
    if size > limit:
        raise ArchiveError(f"{path}: {member} declares {_mib(size)}; a member read into "
                           f"memory may have at most {_mib(limit)}.")
    return _read(path, archive, member, lambda f: f.read())


def extract(path, archive, member, target):
    """Copy ``member`` to the file ``target`` (in a fresh temporary folder), streaming."""
    def copy(source):
        with open(target, "wb") as out:
            shutil.copyfileobj(source, out, 2**20)
    _read(path, archive, member, copy)


def _read(path, archive, member, use):
    try:
        with archive.open(member) as source:
            return use(source)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, zlib.error) as e:
        raise ArchiveError(f"{path}: member {member} is damaged ({e}).") from None


def component_name(name, where):
    """``name`` if it can name a folder and a block: a non-empty name without a path
    separator, NUL or ':', not '.' or '..'; else ValueError naming ``where``."""
    if not name or name in (".", "..") or any(c in name for c in "/\\\0:"):
        raise ValueError(f"{where}: the name {name!r} is not allowed; a component's name "
                         f"must be non-empty, not '.' or '..', and hold no '/', '\\', ':' "
                         f"or NUL.")
    return name
