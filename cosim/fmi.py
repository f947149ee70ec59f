"""A thin, faithful layer over fmpy at the FMI boundary.

It adds only what fmpy leaves to the caller: clear errors that carry the FMU's
own log messages, lookup of variables by name with the valid names in the
message, and typed setting of start values.  Everything else is fmpy's
``FMU2Slave`` / ``FMU2Model``, used as they are.
"""
import difflib
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Model, FMU2Slave, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class FmuError(RuntimeError):
    """An FMU is unusable or refused a call.  The message holds the FMU's log."""


@dataclass
class FmuLog:
    """Collects an FMU instance's log messages through the FMI logger callback."""

    messages: list = field(default_factory=list)

    def __post_init__(self):
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmpy.fmi2.defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = fmpy.fmi2.defaultCallbacks.freeMemory

    def _log(self, env, instance_name, status, category, message):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.messages.append(f"[{label}] {message.decode('utf-8', 'replace')}")

    def text(self):
        return "\n".join(self.messages) if self.messages else "(the FMU logged nothing)"


def read_fmu(path, versions=("2.0",)):
    """Read and check an FMU's model description.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    versions : tuple of str
        The FMI versions the caller can run; "3.0" accepts every FMI 3.x.
        Most of the package drives FMUs through FMI 2.0 calls, hence the default.

    Returns
    -------
    fmpy.model_description.ModelDescription

    Raises
    ------
    FmuError
        If the file is missing, is not an FMU, or is not of one of ``versions``.
    """
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"FMU file not found: {path}")
    try:
        md = fmpy.read_model_description(str(path))
    except Exception as e:
        raise FmuError(f"{path} is not a readable FMU: {e}") from e
    version = "3.0" if md.fmiVersion.startswith("3.") else md.fmiVersion
    if version not in versions:
        takes = " or ".join(f"FMI {v}" for v in versions)
        raise FmuError(f"{path} is an FMI {md.fmiVersion} FMU; this function takes {takes}. "
                       f"Export the model as {takes}.")
    return md


def variable(md, name):
    """Return the model variable called ``name``; the error lists close valid names."""
    for v in md.modelVariables:
        if v.name == name:
            return v
    names = [v.name for v in md.modelVariables]
    close = difflib.get_close_matches(name, names, n=5, cutoff=0.5)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise FmuError(f"{md.modelName} has no variable '{name}'.{hint} "
                   f"Valid names: {', '.join(names)}.")


@contextmanager
def fmu_errors(log, context):
    """Turn fmpy's FMI call failures into an ``FmuError`` with the FMU's log."""
    try:
        yield
    except FMICallException as e:
        raise FmuError(f"{context}: {e}\n{log.text()}") from None


def load_binary(path, md, cls, identifier, platform, instance_name=None):
    """Unzip the FMU ``path`` and load its binary for ``platform`` as fmpy's ``cls``:
    ``(unzip folder, fmpy object)``.  If the binary cannot be loaded (none for this
    platform, or a broken one), the folder is removed and FmuError says what is missing."""
    unzip_dir = fmpy.extract(str(path))
    try:
        return unzip_dir, cls(guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier=identifier,
                              instanceName=instance_name or md.modelName)
    except Exception as e:  # fmpy raises a bare Exception for a missing or bad library
        offered = sorted(p.name for p in (Path(unzip_dir) / "binaries").glob("*"))
        shutil.rmtree(unzip_dir, ignore_errors=True)
        raise FmuError(f"{path}: cannot load its {platform} binary ({e}). The FMU must contain "
                       f"binaries/{platform}/{identifier}{fmpy.sharedLibraryExtension}; it has "
                       f"binaries for: {', '.join(offered) or 'no platform'}.") from None


class InstanceBase:
    """What FMI 2 and FMI 3 instances share (FMPy's ``_FMU`` pattern): the log-backed
    ``errors``, value references by name, and ``close``, safe to repeat.  Subclasses set
    ``md``, ``log``, ``fmu`` (the fmpy object) and ``unzip_dir``."""

    def errors(self, context):
        return fmu_errors(self.log, context)

    def vr(self, name):
        """Return the value reference of the variable ``name``."""
        return variable(self.md, name).valueReference

    def close(self):
        """Terminate if possible and free the instance and its library; safe to repeat."""
        if self.fmu is None:
            return
        try:
            self.fmu.terminate()
        except FMICallException:
            pass  # an instance in the error state (or never initialized) cannot terminate
        self.fmu.freeInstance()
        self.fmu = None
        shutil.rmtree(self.unzip_dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Instance(InstanceBase):
    """One instantiated FMU (Co-Simulation or Model Exchange) with its log.

    Attributes
    ----------
    fmu : fmpy.fmi2.FMU2Slave or fmpy.fmi2.FMU2Model
        The fmpy object; call its methods inside ``with self.errors(...)``.
    md : ModelDescription
    log : FmuLog
    """

    def __init__(self, path, interface="CoSimulation", instance_name=None, logging_on=False):
        self.md = read_fmu(path)
        kind = {"CoSimulation": (self.md.coSimulation, FMU2Slave),
                "ModelExchange": (self.md.modelExchange, FMU2Model)}
        if interface not in kind:
            raise ValueError(f"interface must be 'CoSimulation' or 'ModelExchange', got {interface!r}")
        offered, cls = kind[interface]
        if offered is None:
            raise FmuError(f"{path} does not offer {interface}.")
        self.log = FmuLog()
        self.unzip_dir, self.fmu = load_binary(path, self.md, cls, offered.modelIdentifier,
                                               fmpy.platform, instance_name)
        try:
            self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=logging_on)
        except Exception as e:
            self.fmu.freeLibrary()
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise FmuError(f"fmi2Instantiate of {path} failed.\n{self.log.text()}") from e

    def set(self, values):
        """Set variables by name, e.g. parameters before initialization.

        Parameters
        ----------
        values : dict
            ``{name: value}``; Real, Integer, Enumeration, Boolean and String variables
            are accepted.
        """
        for name, value in values.items():
            v = variable(self.md, name)
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Enumeration": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                      "String": self.fmu.setString}.get(v.type)
            if setter is None:
                raise FmuError(f"Variable '{name}' has type {v.type}, which cannot be set here.")
            with self.errors(f"setting '{name}' = {value!r}"):
                setter([v.valueReference], [value])

    def get(self, names):
        """Return the Real values of the variables ``names`` as a list of floats."""
        vrs = [self.vr(n) for n in names]
        with self.errors(f"reading {', '.join(names)}"):
            return self.fmu.getReal(vrs)

    def initialize(self, values=None, start_time=0.0):
        """Set start values, then run the FMI initialization sequence."""
        with self.errors("fmi2SetupExperiment"):
            self.fmu.setupExperiment(startTime=start_time)
        self.set(values or {})
        with self.errors("initialization (check the parameters named in the log)"):
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()

