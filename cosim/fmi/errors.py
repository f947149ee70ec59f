"""The FMI boundary's error, apart from fmpy: the command line catches it without
loading fmpy for commands that run no FMU."""
from ..master.blocks import EndRequested


class FmuError(RuntimeError):
    """An FMU is unusable or refused a call.  The message holds the FMU's log."""


class FmuTerminated(FmuError, EndRequested):
    """The FMU asked to end the simulation (FMI 2.0: fmi2DoStep returned fmi2Discard with
    the fmi2Terminated status true; FMI 3.0: terminateSimulation): a clean end, not a
    failure.  The run ends there, with every step before that one complete."""

