"""FMI 2.0: an instance of an FMU (Co-Simulation or Model Exchange) and the Co-Simulation block.

The parts FMI 2.0 and 3.0 share are ``cosim.fmi.base``'s; FMI 3.0's own are ``cosim.fmi.fmi3``.
"""
import shutil

import fmpy
from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2LastSuccessfulTime, fmi2Terminated

from .errors import FmuTerminated, end_message, reached
from .base import (_PORT_TYPES, FmuBlockBase, FmuError, FmuLog, InstanceBase,
                   declares_feedthrough, load_binary, read_fmu, start_value, variable)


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
            value = start_value(self.md, v, value)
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


class FmuBlock(FmuBlockBase):
    """An FMI 2.0 Co-Simulation FMU, stepped through fmpy's loaded library.

    The FMI calls go straight to the library's ``fmi2SetReal``, ``fmi2GetReal``
    and ``fmi2DoStep`` with the port buffers passed as pointers (the SET_REAL,
    GET_REAL and DO_STEP ops of ``cosim.master.program``), so a step costs three foreign
    calls and no Python lists.  Integer, Enumeration and Boolean ports go through
    fmpy's getters and setters, in Python.

    The block has direct feedthrough unless the model description declares
    that none of its outputs depends on an input (``declares_feedthrough``).
    Without feedthrough, or under Jacobi coupling, its inputs are set just
    before ``fmi2DoStep``, after every block's outputs at t_k are known, so it
    can close a loop with a plant whose accelerations depend directly on the
    torque.

    Parameters: those of ``FmuBlockBase``.
    """

    FAST_TYPE, TYPED_PORTS, FMI_PREFIX = "Real", _PORT_TYPES, "fmi2"

    def _open(self, path, name):
        return Instance(path, "CoSimulation", instance_name=name)

    def _check_port_type(self, port, name, var):
        if var.type not in _PORT_TYPES:
            raise FmuError(f"{self.name}: port '{port}' is {var.type}; ports are Real, "
                           f"Integer, Enumeration or Boolean (a String is a start value).")

    def _bind(self, md):
        #: {FMI type: (port indices, value references)} of the ports that are not Real,
        #: read and written through their own getters as float64 port values (a CALL op:
        #: with any, the block steps in the Python executor)
        self._bind_typed(md)
        self.feedthrough = declares_feedthrough(md, [self.variable_name(p) for p in self.outputs])
        # fmi2Get/SetReal take the Real ports only: with typed ones, through a buffer of them
        self._u_vr = self._references([self.inputs[i] for i in self._u_fast])
        self._y_vr = self._references([self.outputs[i] for i in self._y_fast])
        dll = self.instance.fmu.dll
        self._set, self._get, self._step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep

    def initialize(self, h, n_steps, start_time=0.0):
        self._h, self._t0 = h, start_time
        self.instance.initialize(self.start_values, start_time=start_time)
        self._c = self.instance.fmu.component

    def _fail(self, what, k, status):
        if what == "fmi2DoStep" and status == 2 and self._terminated():
            end = reached(self._last_successful_time(k), self._time(k + 1))
            raise FmuTerminated(end_message(
                self.name, "fmi2DoStep returned fmi2Discard with fmi2Terminated",
                self._time(k), self._time(k + 1), end), reached_end=end)
        log = self.instance.log.text()
        hint = (f" The FMU logged no reason; it may not accept the step size {self._h} s (check "
                f"its documentation)." if what == "fmi2DoStep" and k == 0 and not log else "")
        raise FmuError(f"{self.name}: {what} returned status {status} at t = {self._time(k):.6g} s."
                       f"{hint} The run stopped there; the trace so far is kept.\n{log}")

    def _last_successful_time(self, k):
        """fmi2LastSuccessfulTime [s], or the step's start where the FMU cannot say."""
        try:
            return float(self.instance.fmu.getRealStatus(fmi2LastSuccessfulTime))
        except Exception:  # noqa: BLE001 - an FMU without the status call
            return self._time(k)

    def _terminated(self):
        """Whether the FMU's fmi2Terminated status is true (False where it cannot say)."""
        try:
            return bool(self.instance.fmu.getBooleanStatus(fmi2Terminated))
        except Exception:  # noqa: BLE001 - an FMU without the status call: not terminated
            return False

    def _write_ops(self, program):
        if self.typed_inputs:
            program.call(self._write_typed)
        program.add("SET_REAL", len(self._u_fast), src=self._u_buffer, vr=self._u_vr, c=self._c,
                    fn=self._set, failure=(self._fail, "fmi2SetReal"))

    def _read_ops(self, program):
        program.add("GET_REAL", len(self._y_fast), dst=self._y_buffer, vr=self._y_vr, c=self._c,
                    fn=self._get, failure=(self._fail, "fmi2GetReal"))
        if self.typed_outputs:
            program.call(self._read_typed)

    def _step_ops(self, program):
        program.add("DO_STEP", c=self._c, fn=self._step, failure=(self._fail, "fmi2DoStep"),
                    t0=self._t0)

