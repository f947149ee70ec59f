"""Reading and writing the JSON files of matrices (model and controller files).

One place for what both share: plain JSON (nested lists, row-major), errors
that name the file and the missing keys, and numpy values made JSON-ready.
"""
import json
from pathlib import Path

import numpy as np

from traces.files import atomic_output


def read(path, required, optional, build, what):
    """``build(**entries)`` from the JSON file ``path``.

    Parameters
    ----------
    required, optional : tuple of str
        Keys that must be there, and keys passed on when they are.
    build : callable
        E.g. the dataclass; its ValueError gets the file name prepended.
    what : str
        "model" or "controller", for the messages.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} file not found: {path}")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e}).") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: a {what} file is a JSON object with {', '.join(required)}; "
                         f"this one holds {type(d).__name__} {str(d)[:40]}.")
    missing = [k for k in required if k not in d]
    if missing:
        raise ValueError(f"{path}: {what} file lacks {', '.join(missing)}; a {what} needs "
                         f"{', '.join(required)}.")
    try:
        return build(**{k: d[k] for k in required}, **{k: d[k] for k in optional if k in d})
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: {e}") from None


def vector(what, values, names, kind):
    """``values`` as a finite float array of len(names); errors name ``what`` and the sizes."""
    try:
        vector = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {values!r}; give a list of {len(names)} numbers, one per "
                         f"{kind[:-1]} ({', '.join(names)}).") from None
    if vector.ndim != 1 or vector.size != len(names):
        raise ValueError(f"{what} has {vector.size} value(s) for {len(names)} {kind} "
                         f"({', '.join(names)}); give one per {kind[:-1]}.")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"{what} = {vector.tolist()} is not finite; give finite numbers.")
    return vector


def write(path, entries):
    """Write ``entries`` as indented JSON; numpy arrays become nested lists.  The file is
    replaced only once it is whole (``traces.files.atomic_output``)."""
    text = json.dumps(entries, indent=1, default=plain)
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def plain(value):
    """A JSON-ready version of a numpy array or scalar, a complex number ([re, im]) or a
    path (for ``json.dumps(default=)``)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return plain(value.item()) if np.iscomplexobj(value) else value.item()
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serializable")
