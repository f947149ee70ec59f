"""One progress convention for controllers and cosim.

Counted work (a simulation's steps, the QR's Hankel columns) reports
``progress(done, total)`` in its own units; a function that tells a person what it is
doing takes ``say(text)``, a line at a time.  ``quarters`` turns a ``say`` into a
``progress`` for counted work.
"""


def quarters(say, line):
    """A ``progress(done, total)`` that says ``line(done, total)`` each time another
    quarter of the work is done since it last spoke, and once at the end.  A count
    that falls (a second pass over the work) is said afresh.

    Parameters
    ----------
    say : callable(str)
        Receives the lines.
    line : callable(done, total) -> str
        The line for ``done`` of ``total`` units of work.

    Returns
    -------
    callable(done, total)
    """
    said = [0.0]  # the fraction of the work last said

    def progress(done, total):
        fraction = done / total
        said[0] = 0.0 if fraction < said[0] else said[0]
        if fraction - said[0] >= 0.25 or (fraction == 1.0 and said[0] < 1.0):
            said[0] = fraction
            say(line(done, total))
    return progress
