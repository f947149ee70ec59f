"""A thin, faithful layer over fmpy at the FMI boundary.

It adds only what fmpy leaves to the caller: clear errors that carry the FMU's
own log messages, lookup of variables by name with the valid names in the
message, and typed setting of start values.  Everything else is fmpy's
``FMU2Slave`` / ``FMU2Model``, used as they are.
"""
import difflib
import math
import numbers
import shutil
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import ctypes

import fmpy
import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from ..master.blocks import Block
from . import archive
from .errors import FmuError
from traces.files import note_input

_STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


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
    note_input(path)
    _check_archive(path)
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


def _check_archive(path):
    """The FMU's members pass ``archive.check`` and its model description is at most
    ``archive.TEXT_LIMIT``, before fmpy reads or extracts anything."""
    try:
        with zipfile.ZipFile(path) as z:
            archive.check(path, z)
            info = z.getinfo("modelDescription.xml")
    except zipfile.BadZipFile:
        raise FmuError(f"{path} is not a readable FMU: it is not a zip file.") from None
    except KeyError:
        raise FmuError(f"{path} is not a readable FMU: it has no modelDescription.xml at "
                       f"its root.") from None
    except archive.ArchiveError as e:
        raise FmuError(str(e)) from None
    if info.file_size > archive.TEXT_LIMIT:
        raise FmuError(f"{path}: modelDescription.xml declares {info.file_size} bytes; at most "
                       f"{archive.TEXT_LIMIT} are read.")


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


#: (bits, signed) of FMI's integer types; FMI 2.0's Integer and Enumeration are 32-bit.
_INTEGER_TYPES = {"Integer": (32, True), "Enumeration": (32, True), "Int8": (8, True),
                  "UInt8": (8, False), "Int16": (16, True), "UInt16": (16, False),
                  "Int32": (32, True), "UInt32": (32, False), "Int64": (64, True),
                  "UInt64": (64, False)}
_REAL_TYPES = ("Real", "Float64", "Float32")


def start_value(md, v, value):
    """``value`` checked for the variable ``v`` of ``md`` before it is set: its Python type
    must fit the variable's (no Boolean for a Real, no number for a Boolean, whole numbers
    within the integer type's range), which the FMI call would otherwise convert
    silently (4294967312 to 16, True to 1.0).  Finite values and the declared range are
    the FMU's to check: ours refuse them with the unit and the range.

    Raises FmuError naming the variable, its type and what is valid."""
    def refuse(valid):
        raise FmuError(f"{md.modelName}: '{v.name}' = {value!r}; its type is {v.type}, "
                       f"give {valid}.")
    is_number = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if v.type in _REAL_TYPES:
        if not is_number:
            refuse("a number")
        return float(value)
    if v.type in _INTEGER_TYPES:
        bits, signed = _INTEGER_TYPES[v.type]
        low, high = (-2 ** (bits - 1), 2 ** (bits - 1) - 1) if signed else (0, 2 ** bits - 1)
        if not (is_number and math.isfinite(value) and value == int(value)
                and low <= int(value) <= high):
            refuse(f"a whole number from {low} to {high}")
        return int(value)
    if v.type == "Boolean" and not isinstance(value, (bool, np.bool_)):
        refuse("true or false")
    if v.type == "String" and not isinstance(value, str):
        refuse("a string")
    return value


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


class FmuBlockBase(Block):
    """What the FMI 2.0 and FMI 3.0 blocks share (FMPy's ``_FMU`` base is the model):
    the ports, the mapping and its conversions, the units and the checks.

    A subclass opens the instance (``_open``), says which variables can be ports
    (``_check_port_type``), sets up its buffers and FMI calls (``_bind``) and
    describes its FMI calls (``_write_ops``, ``_read_ops``, ``_step_ops``); the step
    sequence around them is this class's (``output_ops``, ``advance_ops``).

    Parameters
    ----------
    path : str or Path
    inputs, outputs : list of str
        The port names (default: all the FMU's inputs and outputs, named as in
        the FMU).
    start_values : dict, optional
        Parameter and start values set before initialization.
    mapping : dict, optional
        ``{port: (variable, scale, offset[, unit])}`` for ports whose FMU variable has
        another name, unit or sign (a vendor's plant).  In both directions
        ``port = scale * variable + offset``: outputs are converted after they are
        read from the FMU, inputs before they are set.  Ports not listed map to the
        variable of the same name, unscaled.
    """

    def __init__(self, name, path, inputs=None, outputs=None, start_values=None, mapping=None):
        self.path, self.start_values = path, dict(start_values or {})
        self.mapping = {port: tuple(m) for port, m in (mapping or {}).items()}
        self.instance = self._open(path, name)
        md = self.instance.md
        # by default every scalar that can be a port (a String output is recorded as text);
        # a clock is the master's to tick, not a signal
        inputs = inputs if inputs is not None else [
            v.name for v in md.modelVariables if v.causality == "input" and not v.dimensions
            and v.type not in ("Binary", "Clock", "String")]
        outputs = outputs if outputs is not None else [
            v.name for v in md.modelVariables if v.causality == "output" and not v.dimensions
            and v.type not in ("Binary", "Clock")]
        try:
            texts = [p for p in outputs if self._is_string(md, p, name)]
        except FmuError:
            self.instance.close()
            raise
        super().__init__(name, inputs, [p for p in outputs if p not in texts])
        self.string_outputs, self._texts = texts, {}
        try:
            ports = self.inputs + self.outputs + self.string_outputs
            unknown = sorted(set(self.mapping) - set(ports))
            if unknown:
                raise FmuError(f"{self.name}: the mapping names {', '.join(unknown)}, which are "
                               f"not ports of this block; ports: {', '.join(ports)}.")
            self.start_values = self._checked_start_values(md)
            self._check_causality(md, self.inputs, "input")
            self._check_causality(md, self.outputs, "output")
            self._check_causality(md, self.string_outputs, "output", port_type=False)
            self._string_vr = [self.instance.vr(self.variable_name(p)) for p in texts]
            self.units = {p: u for p in self.inputs + self.outputs if (u := self._unit(md, p))}
            # Mapped ports go through a second buffer of FMU values; unmapped blocks
            # pass the port buffers themselves, so the common case costs nothing.
            self._u_conv = self._conversion(self.inputs, inverse=True)
            self._y_conv = self._conversion(self.outputs, inverse=False)
            self._u_fmu = self.u if self._u_conv is None else np.zeros(len(self.inputs))
            self._y_fmu = self.y if self._y_conv is None else np.zeros(len(self.outputs))
            self._bind(md)
        except FmuError:
            self.instance.close()  # a refused block leaves no instance or unzipped copy behind
            raise
        self._h, self._t0 = 0.0, 0.0

    def _is_string(self, md, port, block):
        """Whether ``port`` is a String output (``string_outputs``); a mapping cannot scale it."""
        var = next((v for v in md.modelVariables if v.name == self.variable_name(port)), None)
        if var is None or var.type != "String":
            return False
        if port in self.mapping and tuple(self.mapping[port][1:3]) not in ((), (1, 0), (1.0, 0.0)):
            raise FmuError(f"{block}: the mapping scales the String output '{port}'; a "
                           f"String can only be renamed (scale 1, offset 0).")
        return True

    def _read_texts(self, k):
        """Step k's String outputs, UTF-8 as FMI says; bytes that are not UTF-8 are
        replaced (U+FFFD), and a NULL string is empty.  Through the FMI call itself: fmpy's
        FMI 3.0 getString would raise on such bytes."""
        fmu, n = self.instance.fmu, len(self._string_vr)
        values = (ctypes.c_char_p * n)()
        vrs = (ctypes.c_uint * n)(*self._string_vr)
        call = getattr(fmu, f"{self.FMI_PREFIX}GetString")
        try:
            call(fmu.component, vrs, n, values, *((n,) if self.FMI_PREFIX == "fmi3" else ()))
        except Exception as e:  # fmpy raises FMICallException, carrying the status
            self._fail(f"{self.FMI_PREFIX}GetString", k, getattr(e, "status", 3))
        self._texts[k] = tuple((v or b"").decode("utf-8", "replace") for v in values)

    def texts(self, k0, k1):
        blank = ("",) * len(self.string_outputs)  # a step not read (none in a whole run)
        return [self._texts.pop(k, blank) for k in range(k0, k1)]

    def _time(self, k):
        """t_k [s]: the time of step k, start_time + k h, as the FMU is given it."""
        return self._t0 + k * self._h

    def _checked_start_values(self, md):
        """The start values, each checked for its variable (``start_value``) when the
        block is made: a wrong name or type is refused before any run starts."""
        try:
            return {n: start_value(md, variable(md, n), v) for n, v in self.start_values.items()}
        except FmuError as e:
            raise FmuError(f"{self.name}: {e}") from None

    def _open(self, path, name):
        """The instance (``cosim.fmi.base.InstanceBase``) of the FMU at ``path``."""
        raise NotImplementedError

    def _check_port_type(self, port, name, var):
        """Raise FmuError if variable ``var`` (``name``) cannot be the port ``port``."""
        raise NotImplementedError

    def _bind(self, md):
        """Value references, FMU-side buffers and the per-step FMI calls."""
        raise NotImplementedError

    def variable_name(self, port):
        """The FMU variable behind ``port``."""
        return self.mapping.get(port, (port,))[0]

    def _unit(self, md, port):
        return port_unit(md, self.mapping.get(port, (port, 1.0, 0.0)), self.name)

    def _references(self, ports):
        return (ctypes.c_uint * len(ports))(
            *(self.instance.vr(self.variable_name(p)) for p in ports))

    def _conversion(self, ports, inverse):
        """(gain, bias) arrays turning one side's values into the other's, or None."""
        scale = np.array([float(self.mapping.get(p, (p, 1.0, 0.0))[1]) for p in ports])
        offset = np.array([float(self.mapping.get(p, (p, 1.0, 0.0))[2]) for p in ports])
        if np.any(scale == 0) or not np.all(np.isfinite(scale)) or not np.all(np.isfinite(offset)):
            raise FmuError(f"{self.name}: a mapping scale is zero or a scale or offset is not "
                           f"finite; scales must be nonzero numbers.")
        if np.all(scale == 1.0) and np.all(offset == 0.0):
            return None
        # inputs: variable = (port - offset) / scale; outputs: port = scale * variable + offset
        return (1.0 / scale, -offset / scale) if inverse else (scale, offset)

    def _check_causality(self, md, ports, causality, port_type=True):
        for port in ports:
            name = self.variable_name(port)
            var = _variable(md, name, self.name)
            if var.causality != causality:
                valid = [x.name for x in md.modelVariables if x.causality == causality]
                raise FmuError(f"{self.name}: '{name}' has causality '{var.causality}', so it "
                               f"cannot be an {causality} port. {causality.capitalize()}s of "
                               f"{md.modelName}: {', '.join(valid)}.")
            if port_type:
                self._check_port_type(port, name, var)

    #: The type whose ports go through the fast raw calls ("Real" or "Float64"), and
    #: {FMI type: fmpy getter/setter suffix} of the port types that go through fmpy's calls.
    FAST_TYPE, TYPED_PORTS = None, {}

    def _bind_typed(self, md):
        """The ports not of FAST_TYPE by type (``typed_inputs``, ``typed_outputs``), and the
        indices and buffers of the FAST_TYPE ones (``_u_fast``, ``_u_buffer``, ...)."""
        self.typed_inputs, self.typed_outputs = (self._typed(md, ports)
                                                 for ports in (self.inputs, self.outputs))
        self._u_fast, self._u_buffer = self._fast_ports(self.inputs, self.typed_inputs,
                                                        self._u_fmu)
        self._y_fast, self._y_buffer = self._fast_ports(self.outputs, self.typed_outputs,
                                                        self._y_fmu)

    def _typed(self, md, ports):
        """{fmpy type: (port indices, value references)} of the ``ports`` not of FAST_TYPE."""
        groups = {}
        for i, port in enumerate(ports):
            kind = _variable(md, self.variable_name(port), self.name).type
            if kind != self.FAST_TYPE:
                indices, vrs = groups.setdefault(self.TYPED_PORTS[kind], ([], []))
                indices.append(i)
                vrs.append(self.instance.vr(self.variable_name(port)))
        return {kind: (np.array(i), vrs) for kind, (i, vrs) in groups.items()}

    @staticmethod
    def _fast_ports(ports, typed, values):
        """(indices of the FAST_TYPE ports, the buffer the raw calls use): ``values``
        itself when every port is of FAST_TYPE."""
        other = {int(i) for indices, _ in typed.values() for i in indices}
        fast = [i for i in range(len(ports)) if i not in other]
        return fast, values if not other else np.zeros(len(fast))

    def _write_typed(self, k):
        """The typed inputs through fmpy's setters; the fast ones into their buffer."""
        self._u_buffer[:] = self._u_fmu[self._u_fast]
        self._write_groups(k, self.typed_inputs)

    def _write_groups(self, k, groups):
        """The inputs of ``groups`` ({fmpy type: (port indices, value references)}) through
        fmpy's setters."""
        for kind, (indices, vrs) in groups.items():
            values = self._u_fmu[indices]
            if kind in _INTEGER_RANGES:
                self._check_integers(kind, k, indices, values)
            self._typed_call(kind, k, vrs, [bool(v) for v in values] if kind == "Boolean"
                             else [float(v) for v in values] if kind in _FLOAT_KINDS
                             else [int(round(v)) for v in values])

    def _check_integers(self, kind, k, indices, values):
        """Refuse a port value its integer type cannot hold, rather than let the cast wrap
        it (a float64 port carries integers exactly up to 2^53)."""
        low, high = _INTEGER_RANGES[kind]
        bad = [i for i, v in enumerate(values.tolist())  # as Python ints: exact at 2^63
               if not np.isfinite(v) or not low <= int(round(v)) <= high]
        if bad:
            i = bad[0]
            port = self.inputs[int(indices[i])]
            raise FmuError(f"{self.name}: input '{port}' = {float(values[i])!r} at t = "
                           f"{self._time(k):.6g} s is outside {kind}'s range [{low}, {high}] "
                           f"(ports carry float64 values). The run stopped there; the trace "
                           f"so far is kept.")

    def _read_typed(self, k):
        """The fast outputs from their buffer; the typed ones through fmpy's getters."""
        self._y_fmu[self._y_fast] = self._y_buffer
        for kind, (indices, vrs) in self.typed_outputs.items():
            self._y_fmu[indices] = self._typed_call(kind, k, vrs)

    def _typed_call(self, kind, k, vrs, values=None):
        """fmpy's get or set of one type's values (as float64 when read); a status above
        Warning stops the run as the fast calls do."""
        direction = "get" if values is None else "set"
        try:
            if values is None:
                return np.array(getattr(self.instance.fmu, f"get{kind}")(vrs), dtype=float)
            getattr(self.instance.fmu, f"set{kind}")(vrs, values)
        except Exception as e:  # fmpy raises FMICallException, carrying the status
            self._fail(f"{self.FMI_PREFIX}{direction.capitalize()}{kind}", k,
                       getattr(e, "status", 3))

    def _write_ops(self, program):
        """_u_fmu to the FMU (the version's set calls)."""
        raise NotImplementedError

    def _read_ops(self, program):
        """_y_fmu from the FMU (the version's get calls)."""
        raise NotImplementedError

    def _step_ops(self, program):
        """The version's doStep from t_k = k h over h."""
        raise NotImplementedError

    def output_ops(self, program):
        """[The inputs,] the get calls, the outputs through the mapping."""
        if self.inputs_early:
            self._input_ops(program)
        self._read_ops(program)
        if self.string_outputs:
            program.call(self._read_texts)
        if self._y_conv is not None:  # port = scale * variable + offset
            program.add("AFFINE", len(self.outputs), dst=self.y, src=self._y_fmu,
                        a=self._y_conv[0], b=self._y_conv[1])

    def advance_ops(self, program):
        """[The inputs,] the doStep."""
        if not self.inputs_early:  # its inputs arrive after all outputs of step k are read
            self._input_ops(program)
        self._step_ops(program)

    def _input_ops(self, program):
        """The inputs through the mapping, then the set calls."""
        if self._u_conv is not None:
            program.add("AFFINE", len(self.inputs), dst=self._u_fmu, src=self.u,
                        a=self._u_conv[0], b=self._u_conv[1])
        self._write_ops(program)

    def initial_ops(self, program):
        if not self.inputs_early:  # the output reads the FMU as its last inputs left it
            self._input_ops(program)
        self.output_ops(program)

    def close(self):
        self.instance.close()


_PORT_TYPES = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
               "Boolean": "Boolean"}
#: fmpy's names of the floating-point port types
_FLOAT_KINDS = ("Real", "Float32", "Float64")
#: The values each integer type (by fmpy's name) holds; 2^63 and 2^64 are floats' nearest.
_INTEGER_RANGES = {"Integer": (-2**31, 2**31 - 1), "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1),
                   "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1),
                   "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
                   "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1)}


def declares_feedthrough(md, output_variables):
    """Whether any of these outputs may depend on an input within a step.

    An output whose ``<Unknown>`` in ``<ModelStructure><Outputs>`` lists its
    dependencies, none of them an input, does not (e.g. an exported controller,
    dependencies=""); an output without a declaration may, so it counts as
    feedthrough, as the FMI standard says.
    """
    declared = {u.variable.name: u for u in md.outputs}
    for name in output_variables:
        unknown = declared.get(name)
        if unknown is None or unknown.dependencies is None:
            return True
        if any(v.causality == "input" for v in unknown.dependencies):
            return True
    return False


def port_unit(md, entry, block):
    """The unit of a port that the mapping ``entry`` (variable, scale, offset[, unit]) ties
    to an FMU variable of block ``block``: the mapping's unit, else the variable's when
    the mapping does not scale it, else '' (unknown)."""
    name, scale, offset, *unit = entry
    if unit:
        return unit[0]
    if float(scale) != 1.0 or float(offset) != 0.0:
        return ""
    var = _variable(md, name, block)
    return var.unit or (var.declaredType.unit if var.declaredType is not None else "") or ""


def _variable(md, name, block):
    try:
        return variable(md, name)
    except FmuError as e:
        raise FmuError(f"{block}: {e}") from None
