"""Reading and writing the JSON files of matrices (model and controller files).

One place for what both share: plain JSON (nested lists, row-major), errors
that name the file and the missing keys, and numpy values made JSON-ready.
"""
import json
import math
from pathlib import Path

import numpy as np

from traces.files import atomic_output, note_input


#: JSON's names of the Python types ``json.loads`` gives back, for the messages.
_JSON_KINDS = {list: "an array", str: "a string", int: "a number", float: "a number",
               bool: "a boolean", type(None): "null"}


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
    note_input(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))  # JSON is UTF-8, whatever the locale
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a {what} file: it is not UTF-8 text ({e}).") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e}).") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: a {what} file is a JSON object with {', '.join(required)}; "
                         f"this one holds {_JSON_KINDS.get(type(d), type(d).__name__)}"
                         f"{'' if d is None else ' ' + json.dumps(d)[:40]}.")
    missing = [k for k in required if k not in d]
    if missing:
        raise ValueError(f"{path}: {what} file lacks {', '.join(missing)}; a {what} needs "
                         f"{', '.join(required)}.")
    ts = d.get("ts")
    if "ts" in required and (isinstance(ts, bool) or not isinstance(ts, (int, float))
                             or not math.isfinite(ts) or not ts > 0):
        raise ValueError(f"{path}: ts = {json.dumps(ts)}; give the sample time, a positive "
                         f"number of seconds.")
    if "provenance" in d and not isinstance(d["provenance"], dict):
        raise ValueError(f"{path}: provenance holds {_JSON_KINDS.get(type(d['provenance']))}; "
                         f"it is a JSON object (or leave it out).")
    try:
        return build(**{k: d[k] for k in required}, **{k: d[k] for k in optional if k in d})
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: {e}") from None


def state_space(what, values, shapes):
    """State-space matrices checked in one place for every user (model and controller
    files, the master's StateSpaceBlock), as python-control's ``_check_shape`` does.

    Parameters
    ----------
    what : str
        Who owns them, for the messages (e.g. "model", "controller").
    values : dict
        ``{name: array-like}``, each made a 2-D float64 array (scalars and vectors too).
    shapes : callable
        ``shapes(arrays) -> ({name: (rows, columns)}, sizes text)``: the shapes the sizes
        read off the arrays imply, e.g. B (n, m) from A (n, n) and B's columns.

    Returns
    -------
    dict of ndarray
    """
    arrays = {}
    for key, value in values.items():
        try:
            arrays[key] = np.atleast_2d(np.asarray(value, dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"{what}: {key} is not a matrix of numbers.") from None
    expected, sizes = shapes(arrays)
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise ValueError(f"{what}: {key} has shape {arrays[key].shape}, expected {shape} "
                             f"for {sizes}.")
        if not np.all(np.isfinite(arrays[key])):
            raise ValueError(f"{what}: {key} holds NaN or Inf entries.")
    return arrays


def abcd_shapes(arrays):
    """The shapes of (A, B, C, D) from A's states, B's inputs and C's outputs."""
    n, m, p = arrays["A"].shape[0], arrays["B"].shape[1], arrays["C"].shape[0]
    return ({"A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m)},
            f"{n} states, {m} inputs and {p} outputs")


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
    """A JSON-ready version of a numpy array or scalar, a complex number ([re, im]), a
    path, or a report with a ``summary()`` (``validation.ValidationReport``,
    ``robustness_report.RobustnessReport``, ...), for ``json.dumps(default=)``."""
    if callable(getattr(value, "summary", None)):
        return value.summary()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return plain(value.item()) if np.iscomplexobj(value) else value.item()
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serializable")
