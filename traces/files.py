"""Writing output files so that no command destroys data.

- ``note_input(path)``: every reader of an input file (system, study, campaign,
  model and controller files, FMUs, SSP packages, traces) records it here while a
  command runs (``command_inputs``, entered by the CLI for each command). A Python
  session outside it records nothing, so it may read a trace and write it again.
- ``refuse_inputs(output, inputs)``: an output that *is* an input (one of ``inputs``
  or any file noted so far: the same file by device and inode, so hard links and
  symlinks count), or that lies in the installed package's own folders (its
  bundled FMUs and examples), is refused. Commands call it before any work
  starts; ``atomic_output`` and the trace writer call it again as they open and
  as they rename, so no output replaces an input, whichever command writes it.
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


#: (device, inode) -> path of every file the running command has read as an input;
#: None outside ``command_inputs``.
_INPUTS = None
#: The folders of the installed packages and of their data (``protect_folder``):
#: outputs never go into them.
_PROTECTED = [Path(__file__).resolve().parents[1] / name
              for name in ("cosim", "controllers", "traces")]


def protect_folder(folder):
    """Refuse outputs inside ``folder`` too (a package's data kept elsewhere, e.g. the
    bundled FMUs that LINKAGE_COSIM_FMU_DIR names)."""
    folder = Path(folder).resolve()
    if folder not in _PROTECTED:
        _PROTECTED.append(folder)


@contextlib.contextmanager
def command_inputs():
    """``with command_inputs():`` run one command: the files it reads are its inputs,
    and none of its outputs may replace them."""
    global _INPUTS
    outer, _INPUTS = _INPUTS, {}
    try:
        yield
    finally:
        _INPUTS = outer


def note_input(path):
    """Record ``path`` as an input of the running command: no output may replace it."""
    if _INPUTS is None:
        return
    try:
        status = os.stat(path)
    except OSError:  # a file that is not there is not read; its reader says so
        return
    _INPUTS.setdefault((status.st_dev, status.st_ino), Path(path))


def _noted_input(output):
    if not _INPUTS:
        return None
    try:
        status = os.stat(output)
    except OSError:
        return None
    return _INPUTS.get((status.st_dev, status.st_ino))


def _package_folder(output):
    where = Path(output).resolve()
    return next((folder for folder in _PROTECTED if where.is_relative_to(folder)), None)


def same_file(a, b):
    """Whether paths ``a`` and ``b`` name one file (same device and inode)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist: they cannot be the same file
        return False


def refuse_inputs(output, inputs=(), option="the output"):
    """Raise OutputError if ``output`` is one of ``inputs`` (paths or None), a file noted
    by ``note_input``, or inside the installed package's folders."""
    source = next((s for s in inputs if s is not None and same_file(output, s)), None)
    source = source or _noted_input(output)
    if source is not None:
        raise OutputError(f"{option} {output} is the input file {source}; writing it would "
                          f"destroy the input. Give another path.")
    folder = _package_folder(output)
    if folder is not None:
        raise OutputError(f"{option} {output} is inside the folder {folder} of the installed "
                          f"package, which holds its bundled FMUs and examples; writing there "
                          f"would change them. Give a path outside it.")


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
def atomic_output(path, option="the output"):
    """``with atomic_output(p) as tmp:`` write ``tmp``; it replaces ``p`` on success,
    unless ``p`` has become an input meanwhile (``refuse_inputs``)."""
    refuse_inputs(path, option=option)
    check_folder(path, option)
    tmp = temporary_path(path)
    try:
        yield tmp
        refuse_inputs(path, option=option)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_csv(path, header, table):
    """A CSV of ``header`` (names) and the rows of ``table``: (N, len(header)) numbers, or
    a list of len(header) columns (N,), of which text ones (str) are written as they are,
    quoted where CSV needs it.  Numbers get 17 significant digits (a float64
    round-trips).  Written through ``atomic_output``."""
    import csv

    import numpy as np
    columns = [np.asarray(c) for c in table] if isinstance(table, list) else None
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as f:
        csv.writer(f).writerow(header)
        if columns is None or all(c.dtype.kind != "U" for c in columns):
            np.savetxt(f, np.column_stack(columns) if columns else table, fmt="%.17g",
                       delimiter=",")
            return
        csv.writer(f).writerows(zip(*(c.tolist() if c.dtype.kind == "U" else
                                      [format(v, ".17g") for v in c.tolist()]
                                      for c in columns)))


def save_figure(fig, path, dpi=120, svg=False):
    """Save a matplotlib figure as PNG through ``atomic_output``; with ``svg``, also as its
    SVG twin beside it (``x.svg``), which an HTML report inlines."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    if svg:
        with atomic_output(Path(path).with_suffix(".svg")) as tmp:
            fig.savefig(tmp, format="svg")


def exclusive_lock(file, path):
    """Lock the open ``file`` (being written as ``path``) for this process, or raise
    OutputError at once if another process holds it."""
    try:
        fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise OutputError(f"{path} is being written by another process (its lock is held); "
                          f"wait for that run or give another path.") from None
