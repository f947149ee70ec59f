"""Blocks of the co-simulation diagram, each with named input and output ports.

A block owns two preallocated float64 arrays, ``u`` (inputs) and ``y``
(outputs), in the order of ``inputs`` and ``outputs``.  At every step k with
t_k = k h, two pieces of work run:

- output: compute ``y`` from the state and, for blocks with direct
  feedthrough, from ``u``;
- advance: move the state from t_k to t_k + h with ``u`` held.

A block describes each once (``cosim.program``): as ops pointing into its
buffers, ``output_ops(program)`` and ``advance_ops(program)`` (the blocks here),
which both executors run, or in Python as ``output(k)`` and ``advance(k)``
(``FunctionBlock``, a user's block), which only the Python executor runs.  The
work is done in place, so the 10 kHz loop allocates nothing.  When the inputs
of step k arrive is the diagram's choice (``cosim.diagram``): before the output
for a feedthrough block under Gauss-Seidel coupling, after every block's output
otherwise.  The diagram sets ``inputs_early`` to say which, and a block that
reads ``u`` in both pieces of work looks at it.
"""
import ctypes
import functools

import numpy as np

from controllers import excitation, matrix_file, rotation

from .fmi import FmuError, Instance, variable


class Block:
    """Base class: names, port buffers, and the no-op life cycle.

    A subclass describes its step with ``output_ops`` and ``advance_ops``, or with
    ``output`` and ``advance`` (module docstring); one it leaves out has no work.
    """

    #: whether ``output`` reads ``u`` (a direct feedthrough path)
    feedthrough = True
    #: whether step k's inputs are in ``u`` before its output; set by the Diagram
    inputs_early = True

    def __init__(self, name, inputs, outputs, units=None):
        self.name = name
        self.inputs = list(inputs)
        self.outputs = list(outputs)
        for kind, ports in (("input", self.inputs), ("output", self.outputs)):
            twice = sorted({p for p in ports if ports.count(p) > 1})
            if twice:
                raise ValueError(f"{name}: {kind} port(s) {', '.join(twice)} named twice; "
                                 f"port names must be unique (check the mapping).")
        #: {port: unit} for the ports whose unit is known (SI, e.g. "m/s2"); traces record it
        self.units = dict(units or {})
        self.u = np.zeros(len(self.inputs))
        self.y = np.zeros(len(self.outputs))

    def initialize(self, h, n_steps):
        """Prepare for ``n_steps`` steps of ``h`` seconds."""

    def prepare(self, k0, k1):
        """Get ready for the chunk of steps k0 <= k < k1 (e.g. compute its source values)."""

    def output(self, k):
        """Compute ``self.y`` at step k (a block written in Python)."""
        self._described_as_ops("output")

    def advance(self, k):
        """Advance the state over step k (a block written in Python)."""
        self._described_as_ops("advance")

    def _described_as_ops(self, work):
        """A block whose work is ops has no Python method to call: say how to step it."""
        if hasattr(self, f"{work}_ops"):
            raise TypeError(f"{self.name}: {type(self).__name__} describes its {work} as ops "
                            f"({work}_ops); step it in a diagram, or on its own with "
                            f"cosim.program.BlockSteps(block, h).{work}(k).")

    def initial_ops(self, program):
        """The work that computes ``self.y`` at t = 0 from the inputs in ``self.u``, before
        step 0 (``cosim.program.initial_program``): the output's."""
        program.describe(self, "output")

    def close(self):
        """Release resources (FMU instances, files)."""


class StateSpaceBlock(Block):
    """Discrete state space x(k+1) = A x + B v, y = C x + D v, v = u - ``input_offset``.

    Sample time ``ts`` [s], which must equal the diagram's step size.  The step
    is one fused product ``[x_next; y] = [[A, B], [C, D]] @ [x; v]`` into
    preallocated buffers.  ``input_offset`` (default none) is e.g. the
    accelerometers' rest reading, which a controller must not act on.
    """

    def __init__(self, name, A, B, C, D, ts, inputs=None, outputs=None, x0=None, units=None,
                 input_offset=None):
        A, B, C, D = matrix_file.state_space(name, {"A": A, "B": B, "C": C, "D": D},
                                             matrix_file.abcd_shapes).values()
        n, m, p = A.shape[0], B.shape[1], C.shape[0]
        super().__init__(name, inputs or [f"u{i + 1}" for i in range(m)],
                         outputs or [f"y{i + 1}" for i in range(p)], units)
        if len(self.inputs) != m or len(self.outputs) != p:
            raise ValueError(f"{name}: {len(self.inputs)} input and {len(self.outputs)} output "
                             f"names for a system with {m} inputs and {p} outputs.")
        self.ts, self.n = float(ts), n
        self.feedthrough = bool(np.any(D))
        self._C = C
        # One product per step.  With feedthrough, output() forms
        # [x_next; y] = [[A, B], [C, D]] [x; u] once u is known.  Strictly proper,
        # advance() forms [x_next; y_next] = [[A, B], [C A, C B]] [x; u], so y at the
        # next step is ready and output() has nothing to do.
        lower = np.hstack([C, D]) if self.feedthrough else np.hstack([C @ A, C @ B])
        self._M = np.ascontiguousarray(np.vstack([np.hstack([A, B]), lower]))
        self._z = np.zeros(n + m)          # [x; v]; without an offset u is v, a view into it
        self._w = np.zeros(n + p)          # [x_next; y]; y is a view into it
        offset = np.zeros(m) if input_offset is None else np.asarray(input_offset, dtype=float)
        if offset.shape != (m,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"{name}: input_offset must be {m} finite numbers, one per input "
                             f"({', '.join(self.inputs)}), not {offset.tolist()}.")
        # v = u + (-offset): the same bits as u - offset, and as the C loop's affine op
        self._negated_offset = -offset if np.any(offset) else None
        self.u = self._z[n:] if self._negated_offset is None else np.zeros(m)
        self._x, self._x_next, self._v = self._z[:n], self._w[:n], self._z[n:]  # views made once
        self.y = self._w[n:]
        self._x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)

    def initialize(self, h, n_steps):
        if abs(h - self.ts) > 1e-12 * self.ts:
            raise ValueError(f"{self.name}: sample time {self.ts} s differs from the diagram's "
                             f"step {h} s; resample the controller or change the step.")
        self._x[:] = self._x0
        self.u[:] = 0.0
        self.y[:] = self._C @ self._x0

    def output_ops(self, program):
        if self.feedthrough:
            self._product(program)

    def advance_ops(self, program):
        # Strictly proper: the product forms x_next and y_next.  With feedthrough under
        # Jacobi coupling, u changed after the output: form x_next again from it.
        if not self.inputs_early:
            self._product(program)
        program.add("COPY", self.n, dst=self._x, src=self._x_next)

    def _product(self, program):
        """v = u + (-offset) (as u * 1 + (-offset): the same bits), then the one product."""
        if self._negated_offset is not None:
            program.add("AFFINE", len(self.inputs), dst=self._v, src=self.u,
                        a=np.ones(len(self.inputs)), b=self._negated_offset)
        program.gemv(self._w, self._M, self._z)


class FunctionBlock(Block):
    """A static map with direct feedthrough: ``function(u, y)`` fills ``y`` in place."""

    def __init__(self, name, function, inputs, outputs, units=None):
        super().__init__(name, inputs, outputs, units)
        self.function = function

    def output(self, k):
        self.function(self.u, self.y)


def controller_block(controller, name="controller"):
    """A StateSpaceBlock running ``controller`` (``controllers.controller_file.Controller``)."""
    return StateSpaceBlock(name, controller.A, controller.B, controller.C, controller.D,
                           controller.ts, inputs=controller.inputs, outputs=controller.outputs,
                           input_offset=controller.input_offset)


class RotationBlock(Block):
    """(6.14): (acc_n, acc_t, theta1, theta2) -> Cartesian (y_acc1, y_acc2) [m/s^2], the
    function of ``controllers.rotation`` (in C: ``fmu/glue/rotation.h``)."""

    def __init__(self, name="rotation"):
        super().__init__(name, [n for n, _, _ in rotation.INPUTS], list(rotation.OUTPUTS),
                         rotation.UNITS)

    def output_ops(self, program):
        program.add("ROTATION", dst=self.y, src=self.u)


def accelerometer_rotation(name="rotation"):
    """The (6.14) block: ``RotationBlock(name)``."""
    return RotationBlock(name)


#: Longest stretch of simulated time [s] the loop steps between two returns to Python:
#: the trace is written, progress is reported and signals are computed per chunk.
CHUNK_TIME = 0.1


def chunk_rows(h):
    """Steps per chunk at step ``h`` [s]."""
    return max(1, int(round(CHUNK_TIME / h)))


class SignalBlock(Block):
    """Sources: references and excitation, one output per signal, no inputs.

    Parameters
    ----------
    signals : dict
        ``{output_name: spec}``; each spec is a dict with a ``kind``:

        - ``"sines"``: ``amplitudes``, ``frequencies`` [Hz], optional ``phases`` [rad]
        - ``"white"``: ``std``, ``seed``, optional ``hold`` (samples held, default 1)
        - ``"prbs"``: ``amplitude``, ``seed``, optional ``hold``; with ``bits``, the
          periodic maximum-length sequence of that register length (period
          (2^bits - 1) hold steps), optional ``channel`` of ``channels`` (shifted by
          channel / channels of a period)
        - ``"multisine"``: ``band`` [Hz, Hz], ``lines``, ``period`` [s], ``rms``; optional
          ``spacing`` ("log", "linear"), ``phases`` ("random", "schroeder"), ``seed``,
          ``channel`` of ``channels`` (the inputs' lines interleave;
          ``controllers.excitation.multisine``)
        - ``"step"``: ``time`` [s], ``amplitude``, optional ``offset``
        - ``"chirp"``: ``amplitude``, ``f0``, ``f1`` [Hz], ``duration`` [s] (linear sweep)
        - ``"constant"``: ``value``
        - ``"samples"``: ``values``, one per step from k = 0 (e.g. a recorded signal)

        Any spec may give a ``unit`` (e.g. ``"m"``), which the trace records.  The noise
        and periodic kinds take ``start`` [s]: zero before it, and the signal's own time
        (its period, its first held value) begins at the first step at or after it.

    Values are computed a chunk at a time (``prepare``), from the integer step
    index, so they never drift, memory does not grow with the run, and the
    stepping loop only copies a row.  Noise is drawn from its seeded generator
    in order, chunk after chunk: the same values as drawing the whole run at once.
    """

    feedthrough = False

    def __init__(self, name, signals):
        for out, spec in signals.items():
            _check_spec(name, out, spec)
        super().__init__(name, [], list(signals),
                         {out: spec["unit"] for out, spec in signals.items() if "unit" in spec})
        self.specs = [dict(spec) for spec in signals.values()]
        self._table, self._h, self._sources = np.zeros((0, len(self.outputs))), 0.0, []

    def initialize(self, h, n_steps):
        self._h = h
        self._table = np.zeros((min(n_steps + 1, chunk_rows(h)), len(self.outputs)))
        self._sources = [_source(spec, n_steps, h, f"{self.name}.{out}")  # fresh noise streams
                         for out, spec in zip(self.outputs, self.specs)]

    def values(self, k0, k1):
        """The signals at steps k0 <= k < k1, shape (k1 - k0, outputs); calls must go forward."""
        t = np.arange(k0, k1) * self._h
        return np.column_stack([source(k0, k1, t) for source in self._sources]) \
            if self._sources else np.zeros((k1 - k0, 0))

    def prepare(self, k0, k1):
        self._table[:k1 - k0] = self.values(k0, k1)

    def output_ops(self, program):
        program.table(self.y, self._table)  # the chunk's rows, filled by prepare in place


#: Per signal kind: (required keys, optional keys); every kind may have a "unit".
_KEYS = {
    "sines": ({"amplitudes", "frequencies"}, {"phases"}),
    "white": ({"std"}, {"seed", "hold", "start"}),
    "prbs": ({"amplitude"}, {"seed", "hold", "bits", "channel", "channels", "start"}),
    "multisine": ({"band", "lines", "period", "rms"},
                  {"spacing", "phases", "seed", "channel", "channels", "start"}),
    "step": ({"time", "amplitude"}, {"offset"}),
    "chirp": ({"amplitude", "f0", "f1", "duration"}, set()),
    "constant": ({"value"}, set()),
    "samples": ({"values"}, set()),
}


def _check_spec(block, out, spec):
    """A signal spec is a table with a known kind, its required keys, and no others."""
    where = f"{block}.{out}"
    if not isinstance(spec, dict):
        raise ValueError(f"{where}: a signal is a table such as {{ kind = \"sines\", "
                         f"amplitudes = [1e-3], frequencies = [1.0] }}, not {spec!r}.")
    kind = spec.get("kind")
    if kind not in _KEYS:
        raise ValueError(f"{where}: unknown signal kind {kind!r}; valid kinds: "
                         f"{', '.join(_KEYS)}.")
    required, optional = _KEYS[kind]
    missing = sorted(required - set(spec))
    unknown = sorted(set(spec) - required - optional - {"kind", "unit"})
    if missing or unknown:
        raise ValueError(f"{where}: a {kind!r} signal "
                         + (f"needs {', '.join(missing)}" if missing else "")
                         + ("; " if missing and unknown else "")
                         + (f"has unknown key(s) {', '.join(unknown)}" if unknown else "")
                         + f". Its keys: {', '.join(sorted(required | optional))}, unit.")
    for key, rule in _RULES.items():
        if key in spec:
            rule(f"{where}: {key}", spec[key])
    if spec.get("channel", 0) >= spec.get("channels", 1):
        raise ValueError(f"{where}: channel = {spec['channel']} of channels = "
                         f"{spec.get('channels', 1)}; channels count from 0.")
    if (kind == "sines") == isinstance(spec.get("phases", [] if kind == "sines" else ""), str):
        raise ValueError(f"{where}: phases = {spec['phases']!r}; a 'sines' signal takes a list "
                         f"of phases [rad], a 'multisine' one of "
                         f"{', '.join(excitation.PHASES)}.")
    if kind == "sines":
        lengths = {k: len(spec[k]) for k in ("amplitudes", "frequencies", "phases") if k in spec}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"{where}: a 'sines' signal needs as many of each as of the "
                             f"others; it has {', '.join(f'{n} {k}' for k, n in lengths.items())}.")


def _number(where, value, minimum=-np.inf, above=False):
    """A finite real number >= ``minimum`` (> with ``above``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < minimum or (above and value == minimum):
        bound = "" if minimum == -np.inf else f" {'>' if above else '>='} {minimum:g}"
        raise ValueError(f"{where} = {value!r}; give a finite number{bound}.")


def _whole(where, value, minimum):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{where} = {value!r}; give a whole number >= {minimum}.")


def _numbers(where, values, minimum=-np.inf):
    """A non-empty list (or array) of finite real numbers >= ``minimum``."""
    array = np.asarray(values) if isinstance(values, (list, tuple, np.ndarray)) else None
    if array is None or array.ndim != 1 or array.size == 0 or array.dtype.kind not in "iuf":
        raise ValueError(f"{where} = {values!r}; give a non-empty list of numbers.")
    bad = ~np.isfinite(array) | (array < minimum)
    if bad.any():
        i = int(np.argmax(bad))
        bound = "" if minimum == -np.inf else f" >= {minimum:g}"
        raise ValueError(f"{where}[{i}] = {array[i].item()!r}; give finite numbers{bound}.")


def _band(where, value):
    if not (isinstance(value, (list, tuple)) and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            and 0 < value[0] < value[1] < np.inf):
        raise ValueError(f"{where} = {value!r}; give [low, high] in Hz, 0 < low < high.")


def _choice(valid):
    def check(where, value):
        if value not in valid:
            raise ValueError(f"{where} = {value!r}; choose one of "
                             f"{', '.join(str(v) for v in valid)}.")
    return check


def _phases(where, value):
    """A multisine's phase rule, or a sines signal's list of phases [rad]."""
    if isinstance(value, str):
        _choice(excitation.PHASES)(where, value)
    else:
        _numbers(where, value)


#: How each key's value is checked: finite numbers, with the bounds that make sense.
_RULES = {
    "amplitudes": _numbers, "phases": _phases,
    "frequencies": lambda w, v: _numbers(w, v, 0.0),
    "std": lambda w, v: _number(w, v, 0.0),
    "amplitude": _number, "offset": _number, "value": _number, "time": _number,
    "f0": lambda w, v: _number(w, v, 0.0), "f1": lambda w, v: _number(w, v, 0.0),
    "duration": lambda w, v: _number(w, v, 0.0, above=True),
    "seed": lambda w, v: _whole(w, v, 0), "hold": lambda w, v: _whole(w, v, 1),
    "values": _numbers,
    "band": _band, "lines": lambda w, v: _whole(w, v, 1),
    "period": lambda w, v: _number(w, v, 0.0, above=True),
    "rms": lambda w, v: _number(w, v, 0.0, above=True),
    "spacing": _choice(excitation.SPACINGS), "bits": _choice(list(excitation.MLS_TAPS)),
    "channel": lambda w, v: _whole(w, v, 0), "channels": lambda w, v: _whole(w, v, 1),
    "start": lambda w, v: _number(w, v, 0.0),
}


class _HeldNoise:
    """A seeded noise stream, each value held for ``hold`` steps, read chunk after chunk."""

    def __init__(self, spec, draw):
        self.hold, self.draw = int(spec.get("hold", 1)), draw
        self.rng = np.random.default_rng(spec.get("seed", 0))
        self.drawn, self.first = np.zeros(0), 0  # held values, the first one's interval index

    def __call__(self, k0, k1):
        j0, j1 = k0 // self.hold, (k1 - 1) // self.hold + 1
        missing = j1 - (self.first + self.drawn.size)
        if missing > 0:
            self.drawn = np.concatenate([self.drawn[j0 - self.first:], self.draw(self.rng, missing)])
            self.first = j0
        held = np.repeat(self.drawn[j0 - self.first:j1 - self.first], self.hold)
        return held[k0 - j0 * self.hold:k1 - j0 * self.hold]


def _source(spec, n_steps, h, where):
    """f(k0, k1, t) -> the values of ``spec`` at steps k0..k1-1 (times t [s]), step h [s]."""
    kind = spec["kind"]
    if kind == "multisine" or (kind == "prbs" and "bits" in spec):
        steps = _started(_periodic(_period(spec, h, where)), _start_step(spec, h))
        return lambda k0, k1, t: steps(k0, k1)
    if kind in ("white", "prbs"):
        noise = _started(_HeldNoise(spec, _DRAWS[kind]), _start_step(spec, h))
        scale = spec["std"] if kind == "white" else spec["amplitude"]
        return lambda k0, k1, t: scale * noise(k0, k1)
    if kind == "samples":
        values = _samples(spec["values"], n_steps + 1)
        return lambda k0, k1, t: values[k0:k1]
    return lambda k0, k1, t: np.broadcast_to(_FUNCTIONS[kind](spec, t), t.shape).astype(float)


def _start_step(spec, h):
    """The first step at or after the spec's ``start`` [s] (0 without one)."""
    return int(np.ceil(spec.get("start", 0.0) / h - 1e-9))


def _started(function, first):
    """f(k0, k1) of a signal whose own steps count from ``first``: zero before it."""
    def values(k0, k1):
        out = np.zeros(k1 - k0)
        if k1 > first:
            lo = max(k0, first)
            out[lo - k0:] = function(lo - first, k1 - first)
        return out
    return values


def _periodic(period):
    """f(k0, k1) repeating the array ``period`` from step 0."""
    return lambda k0, k1: period[np.arange(k0, k1) % period.size]


def _period(spec, h, where):
    """One period of a multisine or a periodic PRBS at step h [s], shape (steps,)."""
    channel, channels = spec.get("channel", 0), spec.get("channels", 1)
    if spec["kind"] == "prbs":
        return excitation.periodic_prbs(spec["bits"], int(spec.get("hold", 1)),
                                        spec["amplitude"], channel, channels, where)
    design = _multisine(tuple(spec["band"]), spec["lines"], float(spec["period"]), float(h),
                        float(spec["rms"]), channels, spec.get("spacing", "log"),
                        spec.get("phases", "random"), spec.get("seed", 0),
                        where.rpartition(".")[0])
    return design.samples[:, channel]


@functools.lru_cache(maxsize=8)
def _multisine(band, lines, period, h, rms, channels, spacing, phases, seed, where):
    """The design, shared by the outputs of one block (each takes its own channel)."""
    return excitation.multisine(band, lines, period, h, rms, channels, spacing, phases, seed,
                                where=where)


_DRAWS = {"white": lambda rng, m: rng.standard_normal(m),
          "prbs": lambda rng, m: 2.0 * rng.integers(0, 2, m) - 1.0}

_FUNCTIONS = {
    "sines": lambda s, t: sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in zip(
        s["amplitudes"], s["frequencies"], s.get("phases", [0.0] * len(s["amplitudes"])))),
    "step": lambda s, t: s.get("offset", 0.0) + s["amplitude"] * (t >= s["time"]),
    "chirp": lambda s, t: s["amplitude"] * np.sin(
        2 * np.pi * (s["f0"] * t + 0.5 * (s["f1"] - s["f0"]) / s["duration"] * t**2)),
    "constant": lambda s, t: np.full(t.size, float(s["value"])),
}


def _samples(values, n):
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size < n:
        raise ValueError(f"'samples' holds {values.size} values for a run of {n} steps; give "
                         f"one value per step including t = 0.")
    return values[:n]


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
        inputs = inputs if inputs is not None else [
            v.name for v in md.modelVariables if v.causality == "input"]
        outputs = outputs if outputs is not None else [
            v.name for v in md.modelVariables if v.causality == "output"]
        super().__init__(name, inputs, outputs)
        try:
            unknown = sorted(set(self.mapping) - set(self.inputs) - set(self.outputs))
            if unknown:
                raise FmuError(f"{self.name}: the mapping names {', '.join(unknown)}, which are "
                               f"not ports of this block; ports: "
                               f"{', '.join(self.inputs + self.outputs)}.")
            self._check_causality(md, self.inputs, "input")
            self._check_causality(md, self.outputs, "output")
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
        self._h = 0.0

    def _open(self, path, name):
        """The instance (``cosim.fmi.InstanceBase``) of the FMU at ``path``."""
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

    def _check_causality(self, md, ports, causality):
        for port in ports:
            name = self.variable_name(port)
            var = _variable(md, name, self.name)
            if var.causality != causality:
                valid = [x.name for x in md.modelVariables if x.causality == causality]
                raise FmuError(f"{self.name}: '{name}' has causality '{var.causality}', so it "
                               f"cannot be an {causality} port. {causality.capitalize()}s of "
                               f"{md.modelName}: {', '.join(valid)}.")
            self._check_port_type(port, name, var)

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


class FmuBlock(FmuBlockBase):
    """An FMI 2.0 Co-Simulation FMU, stepped through fmpy's loaded library.

    The FMI calls go straight to the library's ``fmi2SetReal``, ``fmi2GetReal``
    and ``fmi2DoStep`` with the port buffers passed as pointers (the SET_REAL,
    GET_REAL and DO_STEP ops of ``cosim.program``), so a step costs three foreign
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
        self.typed_inputs, self.typed_outputs = (self._typed(md, ports)
                                                 for ports in (self.inputs, self.outputs))
        self.feedthrough = declares_feedthrough(md, [self.variable_name(p) for p in self.outputs])
        # fmi2Get/SetReal take the Real ports only: with typed ones, through a buffer of them
        self._u_real, self._u_buffer = self._real_ports(self.inputs, self.typed_inputs, self._u_fmu)
        self._y_real, self._y_buffer = self._real_ports(self.outputs, self.typed_outputs, self._y_fmu)
        self._u_vr = self._references([self.inputs[i] for i in self._u_real])
        self._y_vr = self._references([self.outputs[i] for i in self._y_real])
        dll = self.instance.fmu.dll
        self._set, self._get, self._step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep

    def _typed(self, md, ports):
        groups = {}
        for i, port in enumerate(ports):
            kind = _variable(md, self.variable_name(port), self.name).type
            if kind != "Real":
                indices, vrs = groups.setdefault(_PORT_TYPES[kind], ([], []))
                indices.append(i)
                vrs.append(self.instance.vr(self.variable_name(port)))
        return {kind: (np.array(i), vrs) for kind, (i, vrs) in groups.items()}

    @staticmethod
    def _real_ports(ports, typed, values):
        """(indices of the Real ports, the buffer fmi2Get/SetReal use): ``values`` itself
        when every port is Real."""
        other = {int(i) for indices, _ in typed.values() for i in indices}
        real = [i for i in range(len(ports)) if i not in other]
        return real, values if not other else np.zeros(len(real))

    def initialize(self, h, n_steps):
        self._h = h
        self.instance.initialize(self.start_values)
        self._c = self.instance.fmu.component

    def _fail(self, what, k, status):
        log = self.instance.log.text()
        hint = (f" The FMU logged no reason; it may not accept the step size {self._h} s (check "
                f"its documentation)." if what == "fmi2DoStep" and k == 0 and not log else "")
        raise FmuError(f"{self.name}: {what} returned status {status} at t = {k * self._h:.6g} s."
                       f"{hint} The run stopped there; the trace so far is kept.\n{log}")

    def _write_ops(self, program):
        if self.typed_inputs:
            program.call(self._write_typed)
        program.add("SET_REAL", len(self._u_real), src=self._u_buffer, vr=self._u_vr, c=self._c,
                    fn=self._set, failure=(self._fail, "fmi2SetReal"))

    def _read_ops(self, program):
        program.add("GET_REAL", len(self._y_real), dst=self._y_buffer, vr=self._y_vr, c=self._c,
                    fn=self._get, failure=(self._fail, "fmi2GetReal"))
        if self.typed_outputs:
            program.call(self._read_typed)

    def _step_ops(self, program):
        program.add("DO_STEP", c=self._c, fn=self._step, failure=(self._fail, "fmi2DoStep"))

    def _write_typed(self, k):
        """The typed inputs through fmpy's setters; the Real ones into their buffer."""
        self._u_buffer[:] = self._u_fmu[self._u_real]
        for kind, (indices, vrs) in self.typed_inputs.items():
            values = self._u_fmu[indices]
            self._typed_call(kind, k, vrs, [int(round(v)) for v in values]
                             if kind == "Integer" else [bool(v) for v in values])

    def _read_typed(self, k):
        """The Real outputs from their buffer; the typed ones through fmpy's getters."""
        self._y_fmu[self._y_real] = self._y_buffer
        for kind, (indices, vrs) in self.typed_outputs.items():
            self._y_fmu[indices] = self._typed_call(kind, k, vrs)

    def _typed_call(self, kind, k, vrs, values=None):
        """fmpy's get/set of Integer or Boolean values (as float64 when read); a status above
        fmi2Warning stops the run as the Real calls do."""
        direction = "get" if values is None else "set"
        try:
            if values is None:
                return np.array(getattr(self.instance.fmu, f"get{kind}")(vrs), dtype=float)
            getattr(self.instance.fmu, f"set{kind}")(vrs, values)
        except Exception as e:  # fmpy raises FMICallException, carrying the status
            self._fail(f"fmi2{direction.capitalize()}{kind}", k, getattr(e, "status", e))


#: FMI 2.0 port types besides Real, by the name of their getter and setter (an
#: Enumeration goes through the Integer functions).
_PORT_TYPES = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
               "Boolean": "Boolean"}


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
