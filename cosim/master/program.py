"""One step of a diagram as a list of ops, and the Python executor that runs it.

Every block describes its per-step work once, in one of two forms:

- as ops, through ``output_ops(program)`` and ``advance_ops(program)``, which add
  ops of the kinds below pointing into the block's buffers (the bundled blocks);
- in Python, as ``output(k)`` and ``advance(k)`` (a block a user writes): the
  program calls them through a ``CALL`` op.

Whichever form the block's most derived class defines is used, so a subclass
that overrides ``output`` in Python is stepped by its override.

``step_program`` lays a diagram's ops out in ``diagram.schedule``'s order, and
two executors run that one list: ``PythonSteps`` here, each op a numpy
operation or a foreign call, and ``cosim.master.native``, the whole list in one C call
per chunk, calling back into Python for each ``CALL``.  Both give the same bits
(``tests/fmu/test_native.py``).

The op kinds (fields of ``Op``; k is the step, k0 the first step of the chunk):

==========  ==================================================================
COPY        dst[:n] = src[:n]
AFFINE      dst = src * a + b (a mapped port's scale and offset), in that order
SET_REAL    fmi2SetReal(c, vr, n, src) through ``fn``; a status above
            fmi2Warning calls ``failure``
GET_REAL    fmi2GetReal(c, vr, n, dst), the same way
DO_STEP     fmi2DoStep(c, t0 + k h, h, fmi2True), the same way
GEMV        dst = a @ src, as ``numpy.dot(a, src, out=dst)``
TABLE       dst = src[k - k0]: this chunk's row of a table (a signal)
RECORD      dst[k - k0] = src: outputs into the chunk's row of the recorded values
ROTATION    dst = (6.14) of src (``controllers.rotation.rotate``)
CALL        call(k): a block's work in Python (the C executor calls it back)
==========  ==================================================================
"""
import ctypes
from typing import Any, Callable, NamedTuple

import numpy as np

from controllers import rotation

from .blocks import Block


class Op(NamedTuple):
    """One op; the fields a kind does not use stay None (module docstring)."""

    kind: str
    n: int = 0
    dst: Any = None
    src: Any = None
    a: Any = None
    b: Any = None
    vr: Any = None             # value references (a ctypes array)
    c: Any = None              # the fmi2Component (an address)
    fn: Any = None             # the FMI function fmpy loaded
    failure: Any = None        # (fail, what): ``fail(what, k, status)`` raises the block's error
    call: Callable = None      # CALL: call(k)
    t0: float = 0.0            # DO_STEP: the run's start time [s]; the step is from t0 + k h


class Program:
    """Ops in order: ``ops[:n_output]`` run every step, the rest too while k < n_steps
    (they advance the blocks to the next step)."""

    def __init__(self):
        self.ops, self.n_output = [], 0

    def add(self, kind, n=0, **fields):
        """Append an op of ``kind`` with its ``fields`` (those of ``Op``)."""
        self.ops.append(Op(kind, n, **fields))

    def gemv(self, dst, matrix, src):
        """dst = matrix @ src (``numpy.dot``'s bits in both executors)."""
        self.add("GEMV", dst=dst, a=matrix, src=src)

    def table(self, dst, table):
        """dst = row k - k0 of ``table`` (rows, len(dst)), the chunk's values, each step."""
        self.add("TABLE", table.shape[1], dst=dst, src=table)

    def call(self, function):
        """A block's work in Python: ``function(k)`` at each step."""
        self.add("CALL", call=function)

    def describe(self, block, work):
        """Add ``block``'s ``work`` ("output" or "advance") in the form its most derived
        class defines (module docstring); nothing where only ``Block`` does."""
        for cls in type(block).__mro__:
            if cls is Block:
                return
            if f"{work}_ops" in vars(cls):
                return getattr(block, f"{work}_ops")(self)
            if work in vars(cls):
                return self.call(getattr(block, work))


def step_program(diagram, values):
    """The ops of one step of ``diagram``, recording step k into row k - k0 of ``values``.

    The order is ``diagram.schedule``'s: the early blocks' input copies and outputs;
    the late input copies; the record of row k; each block's advance.  Build it after
    every block is initialized: the ops point into the buffers the blocks hold then.

    Raises
    ------
    ValueError
        If ``values`` does not have one column per output.
    """
    n_columns = sum(len(b.outputs) for b in diagram.order)
    if values.ndim != 2 or values.shape[1] != n_columns:
        raise ValueError(f"values has shape {values.shape}; the diagram records {n_columns} "
                         f"outputs per step.")
    program = Program()
    for block, copies in diagram.schedule.early:
        _copies(program, copies)
        program.describe(block, "output")
    for _, copies in diagram.schedule.late:
        _copies(program, copies)
    for block, columns in column_slices(diagram.order):
        if block.outputs:
            program.add("RECORD", len(block.outputs), dst=values[:, columns], src=block.y)
    program.n_output = len(program.ops)
    for block in diagram.order:
        program.describe(block, "advance")
    return program


def initial_program(diagram):
    """Under Jacobi coupling, the ops that set the inputs step 0's outputs are evaluated
    on: every block's initial output (``initial_ops``) and every input copied, once per
    block, so that the values settle through any chain of feedthrough blocks (libcosim
    initializes the same way); nothing under Gauss-Seidel coupling.

    Without it, those inputs would be zeros: a controller behind a separate rotation
    block would see its accelerometer's 1 g rest reading as a one-step kick.
    Gauss-Seidel coupling needs none: a feedthrough block reads its inputs within the
    step, and a strictly proper block's output does not depend on them.
    """
    program = Program()
    if diagram.coupling == "jacobi":
        copies = [(dst, i, src, j) for (dst, i), (src, j) in diagram.sources.items()]
        # the outputs first, so that no input is set before a value reached it (an FMU
        # may refuse a 0 its input's range or enumeration does not allow)
        for block in diagram.order:
            program.describe(block, "output")
        _copies(program, copies)
        for _ in diagram.order:
            for block in diagram.order:
                block.initial_ops(program)
            _copies(program, copies)
    program.n_output = len(program.ops)
    return program


def column_slices(blocks):
    """[(block, slice of its output columns)] in the recorded ``values``."""
    out, start = [], 0
    for b in blocks:
        out.append((b, slice(start, start + len(b.outputs))))
        start += len(b.outputs)
    return out


def _copies(program, copies):
    for dst, i, src, j in copies:  # dst.u[i] = src.y[j]
        program.add("COPY", 1, dst=dst.u[i:], src=src.y[j:])


class PythonSteps:
    """Steps k0 <= k < k1 of a program in Python; ``k`` is the step in progress.

    Each op becomes one Python function of (k, k0), made once.  ``cosim.master.native``
    runs the same ops in C; this is the reference it is tested against.
    """

    def __init__(self, program, n_steps, h):
        every = _functions(program.ops, h)
        self._output, self._all = every[:program.n_output], every
        self.n_steps, self.k, self.op = n_steps, 0, 0

    def __call__(self, k0, k1):
        for k in range(k0, k1):
            self.k = k
            ops, run = self._all if k < self.n_steps else self._output, None
            try:
                for run in ops:
                    run(k, k0)
            except BaseException:
                # the op that raised, which finishes the step of a block that ended the run
                self.op = ops.index(run) if run in ops else 0
                raise
        self.k = k1

    def finish(self, k, k0, after):
        """Step k's ops after op ``after`` (the rest of a step a block ended), then step
        k + 1's outputs, recorded as the first row of a chunk at k + 1."""
        for run in self._all[after + 1:]:
            run(k, k0)
        for run in self._output:
            run(k + 1, k + 1)


def _copy(op, h):
    dst, src, n = op.dst, op.src, op.n
    if n == 1:
        def copy(k, k0):
            dst[0] = src[0]
    else:
        def copy(k, k0):
            dst[:n] = src[:n]
    return copy


def _affine(op, h):
    dst, src, a, b = op.dst, op.src, op.a, op.b

    def affine(k, k0):
        np.multiply(src, a, out=dst)
        np.add(dst, b, out=dst)
    return affine


def _gemv(op, h):
    dst, matrix, src = op.dst, op.a, op.src

    def gemv(k, k0):
        np.dot(matrix, src, out=dst)
    return gemv


def _table(op, h):
    dst, table = op.dst, op.src

    def row(k, k0):
        dst[:] = table[k - k0]
    return row


def _record(op, h):
    values, src = op.dst, op.src

    def record(k, k0):
        values[k - k0] = src
    return record


def _rotation(op, h):
    dst, src = op.dst, op.src

    def rotate(k, k0):
        rotation.rotate(src, dst)
    return rotate


def _call(op, h):
    function = op.call

    def call(k, k0):
        function(k)
    return call


#: A C function returning fmi2Status (int), called on ctypes arguments made once:
#: without argtypes, ctypes converts nothing per call (about 0.5 us saved each).
_BARE_FMI2 = ctypes.CFUNCTYPE(ctypes.c_int)


def _fmi(op, h):
    """SET_REAL, GET_REAL or DO_STEP: one foreign call, its status checked."""
    function = _BARE_FMI2(ctypes.cast(op.fn, ctypes.c_void_p).value)
    component, (fail, what) = ctypes.c_void_p(op.c), op.failure
    if op.kind == "DO_STEP":
        t = ctypes.c_double(0.0)  # the step's start time, updated in place
        args = (component, t, ctypes.c_double(h), ctypes.c_int(1))

        def step(k, k0):
            t.value = op.t0 + k * h
            status = function(*args)
            if status > 1:
                fail(what, k, status)
        return step
    values = op.src if op.kind == "SET_REAL" else op.dst
    args = (component, op.vr, ctypes.c_size_t(op.n),
            values.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def real(k, k0):
        status = function(*args)
        if status > 1:
            fail(what, k, status)
    return real


_PYTHON = {"COPY": _copy, "AFFINE": _affine, "SET_REAL": _fmi, "GET_REAL": _fmi,
           "DO_STEP": _fmi, "GEMV": _gemv, "TABLE": _table, "RECORD": _record,
           "ROTATION": _rotation, "CALL": _call}


class BlockSteps:
    """One block stepped on its own in Python (a test, a benchmark): ``output(k)`` and
    ``advance(k)`` run the work it describes, with ``u`` set by the caller.  Call
    ``block.initialize(h, n_steps)`` first; signal tables count rows from k0 = 0."""

    def __init__(self, block, h):
        self._output, self._advance = (_functions(_described(block, work).ops, h)
                                       for work in ("output", "advance"))

    def output(self, k):
        for run in self._output:
            run(k, 0)

    def advance(self, k):
        for run in self._advance:
            run(k, 0)


def _described(block, work):
    program = Program()
    program.describe(block, work)
    return program


def _functions(ops, h):
    """The Python function of (k, k0) of each op."""
    return [_PYTHON[op.kind](op, h) for op in ops]
