"""Checked number types for the command lines (``argparse`` ``type=``), shared by every
``cosim`` subcommand: a bad value ends in argparse's one-line error and exit 2, before
any work starts.
"""
import argparse
import math


def number(minimum=None, above=False, whole=False, maximum=None):
    """An argparse type: a finite number (an int with ``whole``), >= ``minimum`` (> with
    ``above``) and <= ``maximum``."""
    bound = "" if minimum is None else f" {'>' if above else '>='} {minimum:g}"
    bound += "" if maximum is None else f"{' and' if bound else ''} <= {maximum:g}"
    kind = "whole number" if whole else "finite number"

    def parse(text):
        try:
            value = int(text) if whole else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind}") from None
        if not math.isfinite(value) or (minimum is not None and (
                value < minimum or (above and value == minimum))) or (
                maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"{text}: give a {kind}{bound}")
        return value
    parse.__name__ = kind  # argparse names the type in its messages
    return parse


FINITE = number()
NONNEGATIVE = number(0.0)
POSITIVE = number(0.0, above=True)
COUNT = number(1, whole=True)
NONNEGATIVE_WHOLE = number(0, whole=True)
#: a TCP port; 0 lets the system choose a free one
PORT = number(0, whole=True, maximum=65535)


def commands(text):
    """An argparse type: sinusoidal commands A1,F1,A2,F2 (amplitudes [m] >= 0, frequencies
    [Hz] > 0, all finite) as (amplitudes, frequencies)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or min(
            values[0::2]) < 0 or min(values[1::2]) <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give A1,F1,A2,F2, four finite numbers: "
                                         f"amplitudes [m] >= 0, frequencies [Hz] > 0")
    return values[0::2], values[1::2]


commands.__name__ = "A1,F1,A2,F2"
