"""The FMI boundary's error, apart from fmpy: the command line catches it without
loading fmpy for commands that run no FMU."""
from ..master.blocks import EndRequested


class FmuError(RuntimeError):
    """An FMU is unusable or refused a call.  The message holds the FMU's log."""


class FmuTerminated(FmuError, EndRequested):
    """The FMU asked to end the simulation (FMI 2.0: fmi2DoStep returned fmi2Discard with
    the fmi2Terminated status true; FMI 3.0: terminateSimulation): a clean end, not a
    failure.  ``reached_end``: the FMU reached the step's end (its last successful time),
    so the row there is the run's last; else the row before the step is."""

    def __init__(self, message, reached_end=True):
        super().__init__(message)
        self.reached_end = reached_end


def end_message(name, how, start, end, reached):
    """The message of an FMU's own end in the step from ``start`` to ``end`` [s]."""
    return (f"{name}: the FMU ended the simulation ({how}) in the step from t = {start:.6g} s "
            f"to {end:.6g} s; the run ends with the row at "
            + ("that step's end." if reached else f"its start (the FMU stopped short of "
               f"{end:.6g} s)."))


def reached(last, end):
    """Whether a last successful time [s] is the step's end, to rounding."""
    return last >= end - 1e-9 * max(1.0, abs(end))

