"""The FMI boundary's error, apart from fmpy: the command line catches it without
loading fmpy for commands that run no FMU."""


class FmuError(RuntimeError):
    """An FMU is unusable or refused a call.  The message holds the FMU's log."""
