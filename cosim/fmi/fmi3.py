"""FMI 3.0 Co-Simulation FMUs as blocks of the diagram, through fmpy's ``FMU3Slave``.

``Fmu3Block`` is the FMI 3.0 twin of ``cosim.fmi.fmi2.FmuBlock``: the same
constructor, ports, start values, mapping (``port = scale * variable +
offset``), units and error messages.  The differences are FMI's own:

- ports are scalar variables of a numeric, Boolean or Enumeration type; the
  ``Float64`` ones go through the fast raw calls, the others through fmpy's
  typed getters and setters, as float64 port values (FMI 2.0: ``Real``, and
  Integer, Enumeration, Boolean through fmpy);
- a step is ``fmi3DoStep``, whose out-arguments can ask the master to stop
  (``terminateSimulation``, a clean end of the run) or report a step cut short
  (``earlyReturn``, an error: the master needs every full step).

The instance is created without early return, and without Event Mode unless the FMU
has input clocks, so an FMU handles its events inside ``fmi3DoStep``;
``eventHandlingNeeded`` is then only information and is not acted upon.

**Clocks.** An FMU with periodic input clocks (``intervalVariability`` constant or
fixed, e.g. ``cosim export-controller --fmi-version 3 --clocked``) is instantiated with
Event Mode.  At each tick, t_0 + n T with T a whole number of master steps, its output
op enters Event Mode (after initialization it is there already), activates the ticking
clocks (``fmi3SetClock``), calls ``fmi3UpdateDiscreteStates`` until the FMU needs no
more, enters Step Mode, then reads the outputs; an event the FMU asked for in its last
step (``eventHandlingNeeded``) is handled the same way.  Its inputs are copied before
that under either coupling (``samples_at_output``).  Output clocks, clocks with
changing or countdown intervals, clocked variables as ports, intermediate update,
array ports and Model Exchange / Scheduled Execution are not supported.

``cosim.master.native`` has no ops of its own for FMI 3.0: the block's calls are CALL
ops, which the C loop calls back in Python (the results are the Python loop's).
"""
import ctypes
import shutil
import zipfile
from xml.etree import ElementTree

import fmpy
from fmpy.fmi3 import FMU3Model, FMU3Slave

from .base import FmuBlockBase, declares_feedthrough
from .base import FmuError, FmuLog, InstanceBase, load_binary, read_fmu, start_value, variable
from .errors import FmuTerminated, end_message, reached

_STATUS = ["fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal"]
#: passes of fmi3UpdateDiscreteStates one event may take before the run stops
_MAX_EVENT_ITERATIONS = 100

#: FMI 3.0 types a start value can be given for, and fmpy's setter for each
_SETTERS = {t: f"set{t}" for t in ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16",
                                   "Int32", "UInt32", "Int64", "UInt64", "Boolean", "String")}
_SETTERS["Enumeration"] = "setInt64"  # FMI 3.0 passes enumerations as Int64
#: FMI 3.0 port types besides Float64, by the suffix of fmpy's getter and setter
_TYPED_PORTS = {t: t for t in ("Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                               "Int64", "UInt64", "Boolean")}
_TYPED_PORTS["Enumeration"] = "Int64"
#: every FMI 3.0 port type through fmpy's calls (a Model Exchange block's ports)
_FLOAT64_AND_TYPED = {"Float64": "Float64", **_TYPED_PORTS}


def input_clocks(path, md):
    """[{"name", "valueReference", "intervalVariability", "intervalDecimal",
    "shiftDecimal"}] of the FMU's input clocks, from its model description (fmpy does not
    keep the interval)."""
    names = {v.name for v in md.modelVariables if v.type == "Clock" and v.causality == "input"}
    if not names:
        return []
    with zipfile.ZipFile(path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    return [{"name": c.get("name"), "valueReference": int(c.get("valueReference")),
             "intervalVariability": c.get("intervalVariability"),
             "intervalDecimal": float(c.get("intervalDecimal", "nan")),
             "shiftDecimal": float(c.get("shiftDecimal", "0"))}
            for c in root.iter("Clock") if c.get("name") in names]


class Fmu3Log(FmuLog):
    """``FmuLog`` for FMI 3.0, whose logger gets no instance name argument."""

    def __post_init__(self):
        pass  # fmpy's FMU3Slave wraps the Python callable itself; no FMI 2.0 struct

    def message(self, env, status, category, message):
        """The ``fmi3LogMessageCallback``."""
        self._log(env, None, status, category, message)


class Instance3(InstanceBase):
    """One instantiated FMI 3.0 FMU (Co-Simulation or Model Exchange) with its log.

    The interface of ``cosim.fmi.fmi2.Instance`` (``md``, ``log``, ``fmu``, ``vr``,
    ``set``, ``initialize``, ``close``), for FMI 3.0.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file.
    instance_name : str, optional
        Default: the model name.
    interface : str
        "CoSimulation" (default) or "ModelExchange".
    """

    def __init__(self, path, instance_name=None, interface="CoSimulation"):
        self.md = read_fmu(path, versions=("3.0",))
        #: the input clocks' attributes (``input_clocks``); with any, a Co-Simulation
        #: instance uses Event Mode
        self.input_clocks = input_clocks(path, self.md)
        offered = {"CoSimulation": self.md.coSimulation,
                   "ModelExchange": self.md.modelExchange}[interface]
        if offered is None:
            raise FmuError(f"{path} does not offer {interface}.")
        self.log = Fmu3Log()
        cls = FMU3Slave if interface == "CoSimulation" else FMU3Model
        self.unzip_dir, self.fmu = load_binary(path, self.md, cls, offered.modelIdentifier,
                                               fmpy.platform_tuple, instance_name)
        try:
            if interface == "ModelExchange":
                self.fmu.instantiate(loggingOn=False, logMessage=self.log.message)
            else:
                # No early return, and no Event Mode but for the ticks of input clocks: the
                # FMU steps on its own between communication points, which is what a
                # fixed-step master needs.
                self.fmu.instantiate(loggingOn=False, eventModeUsed=bool(self.input_clocks),
                                     earlyReturnAllowed=False, logMessage=self.log.message)
        except Exception:
            self.fmu.freeLibrary()
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise FmuError(f"fmi3InstantiateCoSimulation of {path} failed.\n"
                           f"{self.log.text()}") from None

    def set(self, values):
        """Set scalar variables by name, e.g. parameters before initialization.

        Parameters
        ----------
        values : dict
            ``{name: value}`` for variables of a numeric, Boolean or String type.
        """
        for name, value in values.items():
            v = variable(self.md, name)
            if v.type not in _SETTERS or v.dimensions:
                raise FmuError(f"Variable '{name}' is {'an array' if v.dimensions else v.type}, "
                               f"which cannot be set here; scalars of type "
                               f"{', '.join(_SETTERS)} can.")
            value = start_value(self.md, v, value)
            with self.errors(f"setting '{name}' = {value!r}"):
                getattr(self.fmu, _SETTERS[v.type])([v.valueReference], [value])

    def initialize(self, values=None, start_time=0.0):
        """Set start values, then enter and exit Initialization Mode (into Step Mode, or,
        with input clocks, into Event Mode)."""
        self.set(values or {})
        with self.errors("initialization (check the parameters named in the log)"):
            self.fmu.enterInitializationMode(startTime=start_time)
            self.fmu.exitInitializationMode()



class Fmu3Block(FmuBlockBase):
    """An FMI 3.0 Co-Simulation FMU, stepped through raw fmi3 calls on fmpy's library.

    A step costs three foreign calls whose arguments are ctypes objects built
    once: ``fmi3SetFloat64`` and ``fmi3GetFloat64`` on pointers into the port
    buffers, and ``fmi3DoStep`` with its time updated in place and its four
    out-arguments preallocated.

    The ports, mapping, units and checks are ``FmuBlockBase``'s, as for
    ``FmuBlock``; only the FMI calls differ.

    Parameters: those of ``cosim.fmi.base.FmuBlockBase``; each port must map to a
    scalar variable of its causality, of type Float64 or one of ``_TYPED_PORTS``.

    Raises
    ------
    FmuError
        At construction for an unusable FMU, unknown variables, ports of the wrong
        causality or type; during the run for a failed call, a requested
        termination or an early return.  Messages name the block, the call, the
        time and hold the FMU's log.
    """

    FAST_TYPE, TYPED_PORTS, FMI_PREFIX = "Float64", _TYPED_PORTS, "fmi3"

    def _open(self, path, name):
        return Instance3(path, instance_name=name)

    def _check_port_type(self, port, name, var):
        if (var.type != "Float64" and var.type not in _TYPED_PORTS) or var.dimensions:
            kind = "an array" if var.dimensions else var.type
            raise FmuError(f"{self.name}: port '{port}' ('{name}') is {kind}; ports must be "
                           f"scalars of type Float64, {', '.join(_TYPED_PORTS)} (a String "
                           f"is a start value).")

    def _bind(self, md):
        """Value references, pointers to the FMU-side buffers, and the three per-step
        functions with their argument tuples, built once.

        The functions are our own ctypes objects for fmpy's loaded symbols, left
        without argtypes: ctypes then passes the prebuilt arguments as they are,
        where fmpy's argtypes convert every argument at every call (2-3x the cost
        of the call, see docs/fmi3.md).  The tuples follow the fmi3 prototypes.
        Ports of other types are grouped by type (``typed_inputs``, ``typed_outputs``:
        {fmpy type: (port indices, value references)}) and go through fmpy's calls.
        """
        self._bind_typed(md)
        self.feedthrough = declares_feedthrough(md, [self.variable_name(p) for p in self.outputs])
        self._u_vr = self._references([self.inputs[i] for i in self._u_fast])
        self._y_vr = self._references([self.outputs[i] for i in self._y_fast])
        self._u_ptr = self._u_buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self._y_ptr = self._y_buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        dll = self.instance.fmu.dll
        instance = ctypes.c_void_p(self.instance.fmu.component)
        n_u, n_y = ctypes.c_size_t(len(self._u_fast)), ctypes.c_size_t(len(self._y_fast))
        # dll[name] makes a new function object (restype int, the fmi3Status), so
        # fmpy's own calls keep their argtypes.
        self._set_float64, self._get_float64, self._do_step = (
            dll[f] for f in ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep"))
        self._set_args = (instance, self._u_vr, n_u, self._u_ptr, n_u)
        self._get_args = (instance, self._y_vr, n_y, self._y_ptr, n_y)
        # fmi3DoStep(instance, t, h, noSetFMUStatePriorToCurrentPoint, eventHandlingNeeded,
        #            terminateSimulation, earlyReturn, lastSuccessfulTime)
        self._t, self._step_size = ctypes.c_double(), ctypes.c_double()
        # _event (eventHandlingNeeded) is information only without Event Mode
        self._event, self._terminate, self._early = (ctypes.c_bool() for _ in range(3))
        self._last_time = ctypes.c_double()
        self._step_args = (instance, self._t, self._step_size, ctypes.c_bool(True),
                           *(ctypes.pointer(x) for x in (self._event, self._terminate,
                                                         self._early, self._last_time)))

    def initialize(self, h, n_steps, start_time=0.0):
        self._h, self._t0 = h, start_time
        self._step_size.value = h
        self._ticks = self._tick_steps(h)
        try:
            self.instance.initialize(self.start_values, start_time=start_time)
        except FmuError as e:
            raise FmuError(f"{self.name}: {e}") from None
        self._in_event_mode, self._ticked = bool(self._ticks), None

    @property
    def samples_at_output(self):
        """A clocked FMU samples its inputs at its tick, in its output op."""
        return bool(self.instance.input_clocks)

    def _tick_steps(self, h):
        """{clock value reference: master steps between its ticks}, each a whole number."""
        steps = {}
        for clock in self.instance.input_clocks:
            name, interval = clock["name"], clock["intervalDecimal"]
            if (clock["intervalVariability"] not in ("constant", "fixed")
                    or not interval > 0 or clock["shiftDecimal"] != 0):
                raise FmuError(f"{self.name}: input clock '{name}' has intervalVariability "
                               f"= {clock['intervalVariability']!r}, intervalDecimal = "
                               f"{interval!r} s, shiftDecimal = {clock['shiftDecimal']!r} s; "
                               f"only periodic input clocks (constant or fixed, an "
                               f"intervalDecimal > 0, no shift) are supported.")
            n = round(interval / h)
            if n < 1 or abs(n * h - interval) > 1e-9 * interval:
                raise FmuError(f"{self.name}: input clock '{name}' ticks every {interval:.17g} "
                               f"s, which is not a whole number of master steps of {h:.17g} "
                               f"s; give a step that divides it.")
            steps[clock["valueReference"]] = n
        return steps

    def _fail(self, what, k, status):
        name = _STATUS[status] if 0 <= status < len(_STATUS) else f"status {status}"
        self._stop(f"{what} returned {name} at t = {self._time(k):.6g} s")

    def _stop(self, problem):
        raise FmuError(f"{self.name}: {problem}. The run stopped there; the trace so far is "
                       f"kept.\n{self.instance.log.text()}")

    # The FMI 3.0 calls run in Python (CALL ops): the C loop knows only FMI 2.0's.
    def _write_ops(self, program):
        program.call(self._write_inputs)

    def _read_ops(self, program):
        if self.instance.input_clocks:
            program.call(self._tick)
        program.call(self._read_outputs)

    def _tick(self, k):
        """At step k: the Event Mode of the clocks ticking at t_k (module docstring), or of
        an event the last step asked for; once per step, as the initial program reads the
        outputs of step 0 too."""
        ticking = [vr for vr, n in self._ticks.items() if k % n == 0]
        if self._ticked == k or not (ticking or self._event.value):
            return
        self._ticked, self._event.value = k, False
        fmu = self.instance.fmu
        try:
            if not self._in_event_mode:
                fmu.enterEventMode()
            if ticking:
                fmu.setClock(ticking, [True] * len(ticking))
            for _ in range(_MAX_EVENT_ITERATIONS):
                more, terminate, *_ = fmu.updateDiscreteStates()
                if terminate:
                    raise FmuTerminated(end_message(
                        self.name, "fmi3UpdateDiscreteStates' terminateSimulation",
                        self._time(k), self._time(k), True), reached_end=False)
                if not more:
                    break
            else:
                self._stop(f"fmi3UpdateDiscreteStates at t = {self._time(k):.6g} s still "
                           f"needed updates after {_MAX_EVENT_ITERATIONS} passes")
            fmu.enterStepMode()
        except FmuTerminated:
            raise
        except FmuError:
            raise
        except Exception as e:  # fmpy raises FMICallException, carrying the status
            self._fail("the Event Mode of a clock tick", k, getattr(e, "status", 3))
        self._in_event_mode = False

    def _step_ops(self, program):
        program.call(self._step_fmu)

    def _write_inputs(self, k):
        if self.typed_inputs:
            self._write_typed(k)
        status = self._set_float64(*self._set_args)
        if status > 1:
            self._fail("fmi3SetFloat64", k, status)

    def _read_outputs(self, k):
        status = self._get_float64(*self._get_args)
        if status > 1:
            self._fail("fmi3GetFloat64", k, status)
        if self.typed_outputs:
            self._read_typed(k)

    def _step_fmu(self, k):
        self._t.value = self._time(k)
        status = self._do_step(*self._step_args)
        if status > 1 or self._terminate.value or self._early.value:
            self._stopped(k, status)

    def _stopped(self, k, status):
        """Raise the error for a step that failed or did not reach the communication point."""
        start, end = self._time(k), self._time(k + 1)
        if self._terminate.value and status <= 2:  # OK, Warning or Discard: a clean end
            done = reached(self._last_time.value, end) and not self._early.value
            raise FmuTerminated(end_message(self.name, "fmi3DoStep's terminateSimulation",
                                            start, end, done), reached_end=done)
        if status > 1:
            self._fail("fmi3DoStep", k, status)
        self._stop(f"fmi3DoStep returned early (earlyReturn) at lastSuccessfulTime = "
                   f"{self._last_time.value:.9g} s, short of the step from t = {start:.6g} s to "
                   f"{end:.6g} s; early return was not allowed, and the master needs every "
                   f"full step")
