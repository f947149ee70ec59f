"""The excitation of an identification experiment, as an [identification] table gives it.

``excitation = { kind = ..., ... }`` with the kind's level (its RMS in the excited ports'
units) and settings, defaults in ``EXCITATIONS``:

- ``white``: ``std``; ``hold`` (steps each value is held), ``duration`` [s];
- ``multisine``: ``rms``; ``band`` [Hz, Hz], ``lines`` (per input), ``period`` [s],
  ``periods`` (in all), ``settle`` (the first periods, left out while the transient
  dies), ``spacing`` ("log", "linear"), ``phases`` ("random", "schroeder");
- ``prbs``: ``amplitude``; ``bits`` (the register: a period of 2^bits - 1 values),
  ``hold``, ``periods``, ``settle``.

A table without ``excitation`` describes held white noise by its plain ``amplitude``
(the std), ``hold`` and ``duration`` keys, as the paper's experiment.
"""
from controllers import excitation as designs

#: Each excitation kind: its level key (the signal's RMS, in the excited ports' units),
#: and its other keys with their defaults.
EXCITATIONS = {
    "white": ("std", {"hold": 100, "duration": 50.0}),
    "multisine": ("rms", {"band": [0.1, 15.0], "lines": 31, "period": 10.0, "periods": 10,
                          "settle": 1, "spacing": "log", "phases": "random"}),
    "prbs": ("amplitude", {"bits": 10, "hold": 100, "periods": 10, "settle": 1}),
}
PERIODIC = ("multisine", "prbs")


def excitation_of(table, where, overrides=None):
    """The excitation an [identification] table describes, every key filled in.

    ``table["excitation"]`` is a table with a ``kind`` and that kind's keys
    (``EXCITATIONS``); without one, the plain ``amplitude``, ``hold`` and ``duration`` keys
    describe held white noise.  ``overrides`` (command-line options: kind, amplitude,
    hold, duration, periods; None leaves a value) apply on top.

    Returns
    -------
    dict
        {"kind": ..., the level key, ...}; refuses unknown kinds and keys, naming ``where``.
    """
    overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
    given = table.get("excitation")
    if given is not None and any(k in table for k in ("amplitude", "hold", "duration")):
        raise ValueError(f"{where}: give the excitation in excitation = {{ ... }} or by "
                         f"amplitude, hold and duration, not both.")
    if given is None:
        if "amplitude" not in table and "amplitude" not in overrides:
            raise ValueError(f"{where} has no amplitude; give the std of a held white excitation "
                             f"in the excited ports' units, e.g. amplitude = 0.1, or an "
                             f"excitation table, e.g. excitation = {{ kind = \"multisine\", "
                             f"rms = 0.1 }}.")
        given = {"kind": "white", **({"std": table["amplitude"]} if "amplitude" in table else {}),
                 **{k: table[k] for k in ("hold", "duration") if k in table}}
    if not isinstance(given, dict) or given.get("kind") not in EXCITATIONS:
        raise ValueError(f"{where}: excitation = {given!r}; give a table with kind = one of "
                         f"{', '.join(EXCITATIONS)}.")
    kind = overrides.pop("kind", given["kind"])
    if kind != given["kind"]:  # the other kind at the same level, with its defaults
        level = given.get(EXCITATIONS[given["kind"]][0])
        given = {"kind": kind, **({EXCITATIONS[kind][0]: level} if level is not None else {})}
    level_key, defaults = EXCITATIONS[kind]
    unknown = sorted(set(given) - {"kind", level_key} - set(defaults))
    if unknown:
        raise ValueError(f"{where}: excitation of kind {kind!r} has unknown key(s) "
                         f"{', '.join(unknown)}; its keys: {level_key}, "
                         f"{', '.join(defaults)}.")
    spec = {"kind": kind, **defaults, **{k: v for k, v in given.items() if k != "kind"}}
    if "amplitude" in overrides:
        spec[level_key] = overrides.pop("amplitude")
    for key, value in overrides.items():
        if key not in defaults:
            raise ValueError(f"{where}: --{key} does not apply to a {kind} excitation; its "
                             f"settings: {level_key}, {', '.join(defaults)}.")
        spec[key] = value
    if level_key not in spec:
        raise ValueError(f"{where}: the {kind} excitation has no {level_key}; give its RMS in "
                         f"the excited ports' units, e.g. {level_key} = 0.1.")
    return spec


def period_steps(spec, ts):
    """Steps per period of a periodic excitation at step ts [s]."""
    if spec["kind"] == "prbs":
        return (2 ** spec["bits"] - 1) * spec["hold"]
    return designs.period_steps(spec["period"], ts)


def duration_of(spec, ts):
    """The excitation's length [s]."""
    if spec["kind"] in PERIODIC:
        return spec["periods"] * period_steps(spec, ts) * ts
    return spec["duration"]
