"""Input files in the FMPy / fmusim convention: a ``time`` column [s], then one column per
input, named as the FMU's variable (``time,u,switch``).

The rules of a table signal (``cosim.master.blocks.table_values``) say how its values
are applied: continuous Real inputs are interpolated linearly, discrete ones and Integer,
Boolean and Enumeration inputs are held, and a repeated time is an event.  Values are
numbers (``true``/``false`` count as 1/0); a String column holds text, quoted or not.
"""
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from traces.files import note_input


class InputFileError(ValueError):
    """An input file that cannot be read as one; the message names the file and the place."""


@dataclass
class InputTable:
    """The columns of an input file: ``times`` [s] (non-decreasing) and, per name, its
    values (a float array, or a list of str for a column of text) and ``texts`` (each
    value as written, unquoted: a String input's text, "007" as "007")."""

    path: Path
    times: np.ndarray
    columns: dict
    texts: dict

    def signal(self, name, hold):
        """The SignalBlock spec (``"table"`` kind) of column ``name``."""
        return {"kind": "table", "times": self.times.tolist(),
                "values": np.asarray(self.columns[name], float).tolist(),
                "interpolation": "hold" if hold else "linear"}


_WORDS = {"true": 1.0, "false": 0.0}


def read(path):
    """Read the input file ``path`` (``InputFileError`` naming the line and column of any
    fault)."""
    path = Path(path)
    note_input(path)
    try:  # utf-8-sig: a spreadsheet's byte order mark is no part of the header
        with open(path, newline="", encoding="utf-8-sig") as f:
            lines = [(n, row) for n, row in enumerate(csv.reader(f), start=1) if row]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputFileError(f"{path}: not a readable CSV input file ({e}).") from None
    if len(lines) < 2:
        raise InputFileError(f"{path}: an input file needs a header (time, then the input "
                             f"names) and at least one row.")
    first, header = lines[0][0], [name.strip().strip('"') for name in lines[0][1]]
    if header[0] != "time" or len(set(header)) != len(header):
        raise InputFileError(f"{path}: line {first}: the header must start with 'time' and "
                             f"name each input once; it is {','.join(header)}.")
    for line, row in lines[1:]:
        if len(row) != len(header):
            raise InputFileError(f"{path}: line {line} has {len(row)} values for the "
                                 f"{len(header)} columns of the header.")
    texts = {name: [row[i].strip().strip('"') for _, row in lines[1:]]
             for i, name in enumerate(header)}
    columns = {name: _column(path, name, [row[i].strip() for _, row in lines[1:]])
               for i, name in enumerate(header)}
    times = columns.pop("time")
    texts.pop("time")
    if isinstance(times, list) or not np.all(np.isfinite(times)):
        raise InputFileError(f"{path}: column 'time' must hold finite numbers of seconds.")
    back = np.flatnonzero(np.diff(times) < 0)
    if back.size:
        i = int(back[0])
        raise InputFileError(f"{path}: line {lines[i + 2][0]}: time {float(times[i + 1])!r} s "
                             f"comes before {float(times[i])!r} s; times must not decrease "
                             f"(a repeated time is an event).")
    return InputTable(path, times, columns, texts)


def _column(path, name, texts):
    """A column as floats, or as a list of str when it holds text that is not a number."""
    values = []
    for text in texts:
        word = text.lower()
        try:
            values.append(_WORDS[word] if word in _WORDS else float(text))
        except ValueError:
            return [t.strip('"') for t in texts]
        if math.isnan(values[-1]):
            raise InputFileError(f"{path}: column '{name}' holds nan; give a number.")
    return np.array(values)
