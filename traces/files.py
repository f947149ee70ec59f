"""Writing output files so that no command destroys data.

- ``refuse_inputs(output, inputs)``: an output that *is* one of the command's
  inputs (the same file by device and inode, so hard links and symlinks count)
  is refused before any work starts.
- ``check_folder(output)``: the output's folder exists and is writable, checked
  before long work rather than after it; ``check_outputs`` does both for all of
  a command's outputs at its start.
- ``atomic_output(path)``: the output is written to a temporary file in the
  same folder and renamed over ``path`` only when the writing succeeded; on any
  error (or Ctrl-C) the temporary file is removed and ``path`` is untouched.
- ``exclusive_lock(file, path)``: an ``fcntl`` lock on a file being written,
  so a second writer of the same path fails at once.
"""
import contextlib
import fcntl
import os
import secrets
from pathlib import Path


class OutputError(ValueError):
    """An output path that would destroy an input or cannot be written; the message says
    which and why."""


def same_file(a, b):
    """Whether paths ``a`` and ``b`` name one file (same device and inode)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist: they cannot be the same file
        return False


def refuse_inputs(output, inputs, option="the output"):
    """Raise OutputError if ``output`` is one of ``inputs`` (paths or None)."""
    for source in inputs:
        if source is not None and same_file(output, source):
            raise OutputError(f"{option} {output} is the input file {source}; writing it would "
                              f"destroy the input. Give another path.")


def check_folder(output, option="the output"):
    """Raise OutputError unless ``output``'s folder exists and is writable, and ``output``
    is not a folder."""
    output = Path(output)
    folder = output.parent if str(output.parent) else Path(".")
    if output.is_dir():
        raise OutputError(f"{option} {output} is a folder; give a file name.")
    if not folder.is_dir():
        raise OutputError(f"{option} {output}: the folder {folder} does not exist.")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {output}: the folder {folder} is not writable.")


def check_outputs(outputs, inputs):
    """Before any long work: each output in ``outputs`` ({option: path or None}) is no
    input and has a writable folder; and no two outputs are one file."""
    given = {option: path for option, path in outputs.items() if path is not None}
    for option, path in given.items():
        refuse_inputs(path, inputs, option)
        check_folder(path, option)
    paths = [Path(p).resolve() for p in given.values()]
    if len(set(paths)) < len(paths):
        raise OutputError(f"outputs {', '.join(f'{o} {p}' for o, p in given.items())}: two of "
                          f"them are the same file; give each its own path.")


def temporary_path(path):
    """A new, empty file beside ``path`` to write into before renaming it over ``path``,
    with the permissions a plain ``open`` would give (mkstemp's 0600 would carry over to
    the output through the rename)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    while True:
        candidate = folder / f".{path.name}.{secrets.token_hex(4)}.partial"
        try:
            os.close(os.open(candidate, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            return candidate
        except FileExistsError:
            continue


@contextlib.contextmanager
def atomic_output(path):
    """``with atomic_output(p) as tmp:`` write ``tmp``; it replaces ``p`` on success."""
    check_folder(path)
    tmp = temporary_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_figure(fig, path, dpi=120):
    """Save a matplotlib figure as PNG through ``atomic_output``."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")


def exclusive_lock(file, path):
    """Lock the open ``file`` (being written as ``path``) for this process, or raise
    OutputError at once if another process holds it."""
    try:
        fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise OutputError(f"{path} is being written by another process (its lock is held); "
                          f"wait for that run or give another path.") from None
