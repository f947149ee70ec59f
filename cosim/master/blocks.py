"""Blocks of the co-simulation diagram, each with named input and output ports.

A block owns two preallocated float64 arrays, ``u`` (inputs) and ``y``
(outputs), in the order of ``inputs`` and ``outputs``.  At every step k with
t_k = k h, two pieces of work run:

- output: compute ``y`` from the state and, for blocks with direct
  feedthrough, from ``u``;
- advance: move the state from t_k to t_k + h with ``u`` held.

A block describes each once (``cosim.master.program``): as ops pointing into its
buffers, ``output_ops(program)`` and ``advance_ops(program)`` (the blocks here),
which both executors run, or in Python as ``output(k)`` and ``advance(k)``
(``FunctionBlock``, a user's block), which only the Python executor runs.  The
work is done in place, so the 10 kHz loop allocates nothing.  When the inputs
of step k arrive is the diagram's choice (``cosim.master.diagram``): before the output
for a feedthrough block under Gauss-Seidel coupling, after every block's output
otherwise.  The diagram sets ``inputs_early`` to say which, and a block that
reads ``u`` in both pieces of work looks at it.
"""
import functools

import numpy as np

from controllers import excitation, matrix_file, rotation


class EndRequested(RuntimeError):
    """Raised by a block that asks to end the run cleanly in the step it was advancing
    (an FMU's terminateSimulation): the step is finished for the other blocks and the
    outputs at its end are read and kept, the run's last row."""


class Block:
    """Base class: names, port buffers, and the no-op life cycle.

    A subclass describes its step with ``output_ops`` and ``advance_ops``, or with
    ``output`` and ``advance`` (module docstring); one it leaves out has no work.
    """

    #: whether ``output`` reads ``u`` (a direct feedthrough path)
    feedthrough = True
    #: whether the output samples the step's inputs under either coupling (a clocked
    #: FMU's tick): its inputs are copied just before its output, under Jacobi too
    samples_at_output = False
    #: names of text outputs (an FMU's String outputs): recorded in the trace, one row of
    #: str per step (``texts``), but not ports, as the port buffers hold float64
    string_outputs = ()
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

    def initialize(self, h, n_steps, start_time=0.0):
        """Prepare for ``n_steps`` steps of ``h`` seconds from ``start_time`` [s].

        Blocks of the master count their steps k from the run's start (a signal's
        t is k h); FMUs are given the time itself, start_time + k h."""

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
                            f"cosim.master.program.BlockSteps(block, h).{work}(k).")

    def texts(self, k0, k1):
        """The ``string_outputs`` of steps k0 <= k < k1, a tuple of str per step; handed
        over once (the block keeps no more than the steps not yet taken)."""
        return [("",) * len(self.string_outputs) for _ in range(k0, k1)]

    def initial_ops(self, program):
        """The work that computes ``self.y`` at t = 0 from the inputs in ``self.u``, before
        step 0 (``cosim.master.program.initial_program``): the output's."""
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

    def initialize(self, h, n_steps, start_time=0.0):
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
        - ``"table"``: ``times`` [s] (non-decreasing; a repeated time is an event) and
          ``values``, optional ``interpolation``: ``"linear"`` (default) or ``"hold"``.
          The rules of FMPy's input files in Co-Simulation, at the run's time t_0 + k h:
          before the first time the first value, after the last the last; a row counts
          from its time on, so at an event the value after it; ``linear`` interpolates
          between rows, ``hold`` keeps the last row's value (``table_values``).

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

    def initialize(self, h, n_steps, start_time=0.0):
        self._h = h
        self._table = np.zeros((min(n_steps + 1, chunk_rows(h)), len(self.outputs)))
        self._sources = [_source(spec, n_steps, h, f"{self.name}.{out}",  # fresh noise streams
                                 start_time) for out, spec in zip(self.outputs, self.specs)]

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
    "table": ({"times", "values"}, {"interpolation"}),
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
    if kind == "table":
        _check_table(where, spec["times"], spec["values"])
    if kind == "sines":
        lengths = {k: len(spec[k]) for k in ("amplitudes", "frequencies", "phases") if k in spec}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"{where}: a 'sines' signal needs as many of each as of the "
                             f"others; it has {', '.join(f'{n} {k}' for k, n in lengths.items())}.")


def _check_table(where, times, values):
    if len(times) != len(values):
        raise ValueError(f"{where}: a 'table' signal needs one value per time; it has "
                         f"{len(times)} times and {len(values)} values.")
    back = np.flatnonzero(np.diff(np.asarray(times, float)) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise ValueError(f"{where}: times[{i}] = {times[i]!r} s comes before times[{i - 1}] = "
                         f"{times[i - 1]!r} s; a table's times must not decrease (a repeated "
                         f"time is an event).")


def _number(where, value, minimum=-np.inf, above=False):
    """A finite real number >= ``minimum`` (> with ``above``)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < minimum or (above and value == minimum):
        bound = "" if minimum == -np.inf else f" {'>' if above else '>='} {minimum:g}"
        raise ValueError(f"{where} = {value!r}; give a finite number{bound}.")


def _whole(where, value, minimum, maximum=2**62):
    """A whole number from ``minimum`` to ``maximum`` (a seed, a hold, a register length:
    beyond 2^62 nothing this master runs is that long, and numpy's integers end)."""
    if isinstance(value, bool) or not isinstance(value, int) or not (
            minimum <= value <= maximum):
        raise ValueError(f"{where} = {value!r}; give a whole number from {minimum} to "
                         f"{maximum}.")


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
    # a hold longer than the longest run (MAX_STEPS) holds nothing
    "seed": lambda w, v: _whole(w, v, 0), "hold": lambda w, v: _whole(w, v, 1, 10**10),
    "values": _numbers,
    "band": _band, "lines": lambda w, v: _whole(w, v, 1),
    "period": lambda w, v: _number(w, v, 0.0, above=True),
    "rms": lambda w, v: _number(w, v, 0.0, above=True),
    "spacing": _choice(excitation.SPACINGS), "bits": _choice(list(excitation.MLS_TAPS)),
    "channel": lambda w, v: _whole(w, v, 0), "channels": lambda w, v: _whole(w, v, 1),
    "start": lambda w, v: _number(w, v, 0.0),
    "times": _numbers, "interpolation": _choice(["linear", "hold"]),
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


def _source(spec, n_steps, h, where, start_time=0.0):
    """f(k0, k1, t) -> the values of ``spec`` at steps k0..k1-1 (times t [s] from the run's
    start), step h [s]; a table's times are the run's, start_time + t."""
    kind = spec["kind"]
    if kind == "table":
        times, values = np.asarray(spec["times"], float), np.asarray(spec["values"], float)
        hold = spec.get("interpolation", "linear") == "hold"
        return lambda k0, k1, t: table_values(times, values, start_time + t, hold)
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


def table_values(times, values, t, hold=False):
    """A table signal (``times`` [s], ``values``) at the times ``t`` [s], by the rules fmpy
    applies an input file with in Co-Simulation (``Input.apply`` after events): a row
    counts from its time on, and a time within 1e-9 (relative) of a row's counts as it."""
    if times.size < 2:
        return np.full(t.shape, values[0] if values.size else 0.0)
    i = np.searchsorted(times, t + 1e-9 * np.abs(t), side="right")  # rows up to t: i
    inside = np.clip(i, 1, times.size - 1)
    if hold:
        out = values[inside - 1]
    else:  # between the last row at or before t and the first after it
        t0, t1 = times[inside - 1], times[inside]
        w0 = (t1 - t) / np.where(t1 > t0, t1 - t0, 1.0)
        out = w0 * values[inside - 1] + (1 - w0) * values[inside]
    # at or before the first time, the first row (also before an event there), as fmpy
    return np.where(t <= times[0], values[0], np.where(i == times.size, values[-1], out))


def _samples(values, n):
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or values.size < n:
        raise ValueError(f"'samples' holds {values.size} values for a run of {n} steps; give "
                         f"one value per step including t = 0.")
    return values[:n]
