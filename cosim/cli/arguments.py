"""Checked number types for the command lines (``argparse`` ``type=``), shared by every
``cosim`` subcommand: a bad value ends in argparse's one-line error and exit 2, before
any work starts.  (Here because ``traces`` is the package every other one may import.)
"""
import argparse
import math


def number(minimum=None, above=False, whole=False):
    """An argparse type: a finite number (an int with ``whole``), >= ``minimum`` (> with
    ``above``)."""
    bound = "" if minimum is None else f" {'>' if above else '>='} {minimum:g}"
    kind = "whole number" if whole else "finite number"

    def parse(text):
        try:
            value = int(text) if whole else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind}") from None
        if not math.isfinite(value) or (minimum is not None and (
                value < minimum or (above and value == minimum))):
            raise argparse.ArgumentTypeError(f"{text}: give a {kind}{bound}")
        return value
    parse.__name__ = kind  # argparse names the type in its messages
    return parse


FINITE = number()
NONNEGATIVE = number(0.0)
POSITIVE = number(0.0, above=True)
COUNT = number(1, whole=True)
NONNEGATIVE_WHOLE = number(0, whole=True)
