"""The stepping loop in C, for diagrams whose blocks it knows.

``build`` compiles a diagram into a flat program of ops that point into the
blocks' buffers (``native/loop.c`` says what each op does) and returns a
stepper with the interface of ``cosim.simulator.PythonSteps`` that runs a
whole chunk of steps in one C call.  It gives the same bits as the Python
loop: the FMI calls go to the functions fmpy loaded, the state-space product
to the very ``cblas_dgemv`` that ``numpy.dot`` calls, and every other op does
numpy's operations in numpy's order.

``build`` returns None, and the simulator steps in Python, when

- the library is not there.  ``pip install .`` builds it into this package; a
  run from the source tree (PYTHONPATH) has none.  The environment variable
  ``LINKAGE_COSIM_NATIVE_LIB`` names a library to use instead, e.g. one built
  by hand for development (fmpy ships the FMI headers)::

      FMI2=$(python -c "import fmpy, os; print(os.path.dirname(fmpy.__file__))")/c-code
      cc -O2 -shared -fPIC -ffp-contract=off -I "$FMI2" cosim/native/loop.c \\
         -o /tmp/cosim_native.so -lm
      export LINKAGE_COSIM_NATIVE_LIB=/tmp/cosim_native.so

- a block's own class does not define ``native_output`` and ``native_advance``
  (a subclass may step differently, so a base's do not count), or they raise
  ``cosim.blocks.NotNative`` for its configuration (an FMU with Integer or
  Boolean ports, a state-space product numpy does not send to gemv, numpy's
  ``cblas_dgemv`` not found).  Today FmuBlock, SignalBlock, RotationBlock and
  StateSpaceBlock define them.

A block's ops sit next to its ``output`` and ``advance`` and mirror them: a
change to one needs the same change to the other, and ``tests/test_native.py``
shows any difference.
"""
import ctypes
import functools
import os
from pathlib import Path

import numpy as np

from .blocks import NotNative

LIBRARY_ENV = "LINKAGE_COSIM_NATIVE_LIB"

# Names numpy builds give cblas_dgemv, with the int width of their arguments:
# numpy's wheels rename the OpenBLAS they bundle (64-bit ints, "64_" suffix).
_DGEMV_NAMES = [("scipy_cblas_dgemv64_", "GEMV64"), ("cblas_dgemv64_", "GEMV64"),
                ("scipy_cblas_dgemv", "GEMV32"), ("cblas_dgemv", "GEMV32")]


class Op(ctypes.Structure):
    """One op of the C program: the layout of ``Op`` in loop.c."""

    _fields_ = [("kind", ctypes.c_int32), ("n", ctypes.c_int32), ("rows", ctypes.c_int64),
                ("stride", ctypes.c_int64), ("dst", ctypes.c_void_p), ("src", ctypes.c_void_p),
                ("a", ctypes.c_void_p), ("b", ctypes.c_void_p), ("vr", ctypes.c_void_p),
                ("c", ctypes.c_void_p), ("fn", ctypes.c_void_p)]


class _Unsupported(Exception):
    """The diagram holds a block the C loop does not know."""


@functools.cache
def library():
    """The loaded stepping library (``ctypes.CDLL``), or None where it is not installed."""
    path = os.environ.get(LIBRARY_ENV) or _packaged_library()
    if path is None:
        return None
    lib = ctypes.CDLL(str(path))
    lib.cosim_op_kinds.restype, lib.cosim_op_size.restype = ctypes.c_char_p, ctypes.c_int64
    if lib.cosim_op_size() != ctypes.sizeof(Op):
        raise RuntimeError(f"{path}: its Op has {lib.cosim_op_size()} bytes, this module's "
                           f"{ctypes.sizeof(Op)}; rebuild the library (pip install .).")
    lib.cosim_run.argtypes = [ctypes.POINTER(Op), ctypes.c_int64, ctypes.c_int64,
                              ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, ctypes.c_double,
                              ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_int32)]
    lib.cosim_run.restype = ctypes.c_int64
    return lib


@functools.cache
def op_kind(name):
    """The number of op kind ``name`` (``COPY``, ``GEMV64``, ...), as loop.c lists them."""
    return library().cosim_op_kinds().decode().split().index(name)


def _packaged_library():
    here = Path(__file__).resolve().parent
    return next((p for p in (here / f"cosim_native{s}" for s in (".so", ".dylib", ".dll"))
                 if p.is_file()), None)


@functools.cache
def numpy_dgemv():
    """(address, op kind) of the ``cblas_dgemv`` that ``numpy.dot`` calls, or None.

    dlsym on numpy's core extension also searches the libraries it loaded, so
    this finds numpy's BLAS without knowing its file.  The function found is
    trusted only once it has matched ``numpy.dot`` bit for bit.
    """
    lib = library()
    if lib is None:
        return None
    try:
        from numpy._core import _multiarray_umath as core
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as core
    numpy_core = ctypes.CDLL(core.__file__)
    for name, kind in _DGEMV_NAMES:
        function = getattr(numpy_core, name, None)
        if function is not None:
            address = ctypes.cast(function, ctypes.c_void_p).value
            return (address, kind) if _matches_numpy_dot(lib, address, kind) else None
    return None


def _matches_numpy_dot(lib, address, kind):
    """Whether the gemv op gives StateSpaceBlock's np.dot bits on products of a few shapes."""
    rng = np.random.default_rng(0)
    for rows, cols in ((18, 20), (3, 2), (7, 11), (33, 40)):
        M, z = rng.standard_normal((rows, cols)), rng.standard_normal(cols)
        got, expected = np.empty(rows), np.empty(rows)
        np.dot(M, z, out=expected)
        ops = (Op * 1)(Op(kind=op_kind(kind), n=cols, rows=rows, dst=got.ctypes.data,
                          src=z.ctypes.data, a=M.ctypes.data, fn=address))
        lib.cosim_run(ops, 1, 1, 0, 1, 0, 0.0, ctypes.byref(ctypes.c_int64()),
                      ctypes.byref(ctypes.c_int32()))
        if not np.array_equal(got, expected):
            return False
    return True


def build(diagram, values, n_steps, h):
    """A C stepper with the interface of ``PythonSteps``, or None.

    Call it after every block is initialized: the ops point into the buffers
    the blocks hold then.  ``values`` is the chunk buffer: step k of a chunk
    that starts at k0 is recorded in row k - k0.

    Raises
    ------
    ValueError
        If ``values`` does not have one column per output.
    """
    n_columns = sum(len(b.outputs) for b in diagram.order)
    if values.ndim != 2 or values.shape[1] != n_columns:  # C would write past its end
        raise ValueError(f"values has shape {values.shape}; the diagram records {n_columns} "
                         f"outputs per step.")
    lib = library()
    if lib is None or values.dtype != np.float64 or not values.flags.c_contiguous:
        return None
    try:
        program = _Program(diagram, values, n_steps)
    except (_Unsupported, NotNative):
        return None
    return NativeSteps(lib, program, n_steps, h)


class NativeSteps:
    """Steps k0 <= k < k1 in one C call; ``k`` is the step in progress, as in PythonSteps."""

    def __init__(self, lib, program, n_steps, h):
        self._run, self._program = lib.cosim_run, program
        self._ops = (Op * len(program.ops))(*program.ops)
        self._k_failed, self._status = ctypes.c_int64(), ctypes.c_int32()
        self.n_steps, self.h, self.k = n_steps, h, 0

    def __call__(self, k0, k1):
        if not 0 <= k0 <= k1 <= self.n_steps + 1:
            raise ValueError(f"steps {k0} to {k1} are outside the run's 0 to {self.n_steps}.")
        if k1 - k0 > self._program.rows:  # C would run past the chunk buffers
            raise ValueError(f"a chunk of {k1 - k0} steps; the buffers hold "
                             f"{self._program.rows}.")
        # Rows before k0 are complete; an interrupt that lands right after the
        # C call returns costs this chunk and no more.
        self.k = k0
        failed = self._run(self._ops, len(self._ops), self._program.n_output, k0, k1,
                           self.n_steps, self.h, ctypes.byref(self._k_failed),
                           ctypes.byref(self._status))
        if failed >= 0:
            self.k = self._k_failed.value
            fail, what = self._program.failures[failed]
            fail(what, self.k, self._status.value)  # raises the Python loop's FmuError
        self.k = k1


class _Program:
    """A diagram as ops: ``ops[:n_output]`` run every step, the rest advance the blocks.

    The order is ``diagram.schedule``'s, as PythonSteps runs it: the early
    blocks' input copies and outputs; the late input copies; the record of row
    k; then each block's advance.  ``failures[i]`` is ``(fail, FMI function)`` for
    the FMI ops, ``fail(what, k, status)`` (given by the block) raising its error;
    ``keep`` holds every array an op points into.
    """

    def __init__(self, diagram, values, n_steps):
        blocks = diagram.order
        self.n_steps, self.rows = n_steps, values.shape[0]  # rows: the longest chunk
        self.ops, self.failures, self.keep = [], {}, [values]
        compilers = {b: _compiler(b) for b in blocks}
        for b, copies in diagram.schedule.early:
            self._copies(copies)
            compilers[b][0](b, self)
        for _, copies in diagram.schedule.late:
            self._copies(copies)
        self._record(blocks, values)
        self.n_output = len(self.ops)
        for b in blocks:
            compilers[b][1](b, self)

    def add(self, kind, n=0, dst=None, src=None, a=None, b=None, vr=None, c=None, fn=None,
            rows=0, stride=0, failure=None):
        """Append an op of kind ``kind`` (its name in loop.c's OP_KINDS); array arguments
        (numpy or ctypes) are kept alive and passed by address."""
        if failure is not None:
            self.failures[len(self.ops)] = failure
        if fn is not None and not isinstance(fn, int):
            fn = _function(fn)
        self.ops.append(Op(kind=op_kind(kind), n=n, rows=rows, stride=stride,
                           dst=self._address(dst), src=self._address(src), a=self._address(a),
                           b=self._address(b), vr=self._address(vr), c=c, fn=fn))

    def gemv(self, dst, matrix, src):
        """dst = matrix @ src through the ``cblas_dgemv`` that ``numpy.dot(matrix, src,
        out=dst)`` calls, so the same bits; NotNative where it is not found."""
        found = numpy_dgemv()
        if found is None:
            raise NotNative("numpy's cblas_dgemv was not found")
        address, kind = found
        rows, cols = matrix.shape
        self.add(kind, cols, dst=dst, src=src, a=matrix, fn=address, rows=rows)

    def table(self, dst, table):
        """dst = row k - k0 of ``table``, the chunk's values (C order), each step."""
        if not table.flags.c_contiguous:  # row r must start at r * (number of columns)
            raise NotNative("a table not in C order")
        self.rows = min(self.rows, table.shape[0])
        self.add("TABLE", table.shape[1], dst=dst, src=table, stride=table.shape[1])

    def _address(self, x):
        if x is None or isinstance(x, int):
            return x
        self.keep.append(x)
        return x.ctypes.data if isinstance(x, np.ndarray) else ctypes.addressof(x)

    def _copies(self, copies):
        for dst, i, src, j in copies:  # u[i] = y[j], as PythonSteps does
            self.add("COPY", 1, dst=dst.u[i:], src=src.y[j:])

    def _record(self, blocks, values):
        start = 0
        for b in blocks:  # the columns of simulator.column_slices
            if b.outputs:
                self.add("RECORD", len(b.outputs), dst=values.ctypes.data + 8 * start,
                         src=b.y, stride=values.shape[1])
            start += len(b.outputs)


def _compiler(block):
    """(output, advance) functions adding ``block``'s ops to a _Program: its own class's
    ``native_output`` and ``native_advance`` (cosim.blocks.Block)."""
    own = vars(type(block))
    if "native_output" not in own or "native_advance" not in own:
        raise _Unsupported(block.name)
    return own["native_output"], own["native_advance"]


def _function(ctypes_function):
    """The address of a function fmpy loaded, for the C loop to call directly."""
    return ctypes.cast(ctypes_function, ctypes.c_void_p).value
