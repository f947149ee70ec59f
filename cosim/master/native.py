"""The stepping loop in C, for programs whose ops it knows.

``build`` packs a ``cosim.master.program`` program (a diagram's step as ops pointing
into the blocks' buffers; ``native/loop.c`` says what each op does) into C
structs and returns a stepper with the interface of
``cosim.master.program.PythonSteps`` that runs a whole chunk of steps in one C call.
It gives the same bits as the Python executor: the FMI calls go to the
functions fmpy loaded, the state-space product to the very ``cblas_dgemv`` that
``numpy.dot`` calls, and every other op does numpy's operations in numpy's order.

``build`` returns None, and the simulator steps in Python, when

- the library is not there.  ``pip install .`` builds it into this package; a
  run from the source tree (PYTHONPATH) has none.  The environment variable
  ``LINKAGE_COSIM_NATIVE_LIB`` names a library to use instead, e.g. one built
  by hand for development (fmpy ships the FMI headers)::

      FMI2=$(python -c "import fmpy, os; print(os.path.dirname(fmpy.__file__))")/c-code
      cc -O2 -shared -fPIC -ffp-contract=off -I "$FMI2" -I fmu/glue cosim/master/native/loop.c \\
         -o /tmp/cosim_native.so -lm
      export LINKAGE_COSIM_NATIVE_LIB=/tmp/cosim_native.so

- an op is one C cannot run: a product numpy does not send to gemv (a
  vector), numpy's ``cblas_dgemv`` not found, or a table or record whose rows
  are not contiguous.

A CALL op (a block's work written in Python, FMI 3.0 calls, an FMU's Integer or
Boolean ports) is a ctypes callback the loop calls at its place in the step,
so a diagram with a few such blocks still steps in C around them; each costs a
round trip into Python (``_Callback``).
"""
import ctypes
import functools

import numpy as np

from traces import libraries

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
                ("c", ctypes.c_void_p), ("fn", ctypes.c_void_p), ("t0", ctypes.c_double)]


class _Unsupported(Exception):
    """The program holds an op the C loop cannot run."""


@functools.cache
def library():
    """The loaded stepping library (``ctypes.CDLL``), or None where it is not installed."""
    path = libraries.find(LIBRARY_ENV, __file__, "cosim_native")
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
def op_kinds():
    """The op kinds' names (``COPY``, ``GEMV64``, ...) in their order in loop.c."""
    return tuple(library().cosim_op_kinds().decode().split())


def op_kind(name):
    """The number of op kind ``name``, as loop.c lists them."""
    return op_kinds().index(name)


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


def build(program, n_steps, h):
    """A C stepper for ``program`` (``cosim.master.program``) with the interface of
    ``PythonSteps``, or None where the library or an op is not supported (module
    docstring)."""
    lib = library()
    if lib is None:
        return None
    try:
        return NativeSteps(lib, _Packed(program), n_steps, h)
    except _Unsupported:
        return None


class NativeSteps:
    """Steps k0 <= k < k1 in one C call; ``k`` is the step in progress, as in PythonSteps."""

    def __init__(self, lib, packed, n_steps, h):
        self._run, self._packed = lib.cosim_run, packed
        self._k_failed, self._status = ctypes.c_int64(), ctypes.c_int32()
        self.n_steps, self.h, self.k, self.op = n_steps, h, 0, 0

    def __call__(self, k0, k1):
        if not 0 <= k0 <= k1 <= self.n_steps + 1:
            raise ValueError(f"steps {k0} to {k1} are outside the run's 0 to {self.n_steps}.")
        if k1 - k0 > self._packed.rows:  # C would run past the chunk buffers
            raise ValueError(f"a chunk of {k1 - k0} steps; the buffers hold "
                             f"{self._packed.rows}.")
        # Rows before k0 are complete; an interrupt that lands right after the
        # C call returns costs this chunk and no more.
        self.k = k0
        packed = self._packed
        failed = self._run(packed.ops, len(packed.ops), packed.n_output, k0, k1, self.n_steps,
                           self.h, ctypes.byref(self._k_failed), ctypes.byref(self._status))
        if failed >= 0:
            self.k, self.op = self._k_failed.value, failed
            fail, what = packed.failures[failed]
            fail(what, self.k, self._status.value)  # raises the Python executor's error
        self.k = k1


class _Packed:
    """A program as C ``Op`` structs; ``failures[i]`` is op i's ``(fail, what)``, ``rows``
    the longest chunk its tables and records hold, ``keep`` every object an op points
    into."""

    def __init__(self, program):
        self.n_output, self.failures, self.keep, self.rows = program.n_output, {}, [], 2 ** 62
        structs = []
        for i, op in enumerate(program.ops):
            if op.kind == "CALL":
                op = self._callback(op)
            if op.failure is not None:
                self.failures[i] = op.failure
            structs.append(self._packed(op))
        self.ops = (Op * len(structs))(*structs)

    def _packed(self, op):
        """GEMV, TABLE and RECORD with their C details; the other kinds loop.c knows
        (COPY, AFFINE, the FMI calls, ROTATION, CALL) with the fields as they are."""
        special = {"GEMV": self._gemv, "TABLE": self._table, "RECORD": self._record}
        if op.kind in special:
            return special[op.kind](op)
        if op.kind not in op_kinds():
            raise _Unsupported(op.kind)
        return self._struct(op.kind, op)

    def _callback(self, op):
        """A CALL op with its Python function as a C function pointer, and as its failure
        the exception the function raised."""
        callback = _Callback(op.call)
        self.keep.append(callback)
        return op._replace(fn=ctypes.cast(callback.pointer, ctypes.c_void_p).value,
                           failure=(callback.fail, "CALL"))

    def _gemv(self, op):
        found, (rows, cols) = numpy_dgemv(), op.a.shape
        # numpy.dot calls gemv only for a C-ordered matrix (not a vector)
        if found is None or min(rows, cols) <= 1 or not op.a.flags.c_contiguous:
            raise _Unsupported("GEMV")
        address, kind = found
        return self._struct(kind, op._replace(n=cols, fn=address), rows=rows)

    def _table(self, op):
        return self._struct(op.kind, op, stride=self._row_stride(op.src))

    def _record(self, op):
        return self._struct(op.kind, op, stride=self._row_stride(op.dst))

    def _row_stride(self, rows):
        """The distance between rows [doubles] of a 2-D array whose rows are contiguous."""
        if rows.dtype != np.float64 or rows.strides[1] != 8 or rows.strides[0] % 8:
            raise _Unsupported("rows that are not contiguous")
        self.rows = min(self.rows, rows.shape[0])
        return rows.strides[0] // 8

    def _struct(self, kind, op, rows=0, stride=0):
        fn = op.fn if op.fn is None or isinstance(op.fn, int) else _function(op.fn)
        return Op(kind=op_kind(kind), n=op.n, rows=rows, stride=stride,
                  dst=self._address(op.dst), src=self._address(op.src), a=self._address(op.a),
                  b=self._address(op.b), vr=self._address(op.vr), c=op.c, fn=fn, t0=op.t0)

    def _address(self, x):
        if x is None:
            return None
        self.keep.append(x)
        return x.ctypes.data if isinstance(x, np.ndarray) else ctypes.addressof(x)


#: The C type of a CALL op's function (loop.c's call_fn): int32 status of int64 k.
_CALL_FN = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64)
_FMI2_ERROR = 3  # fmi2Error: what a CALL returns once its Python function raised


class _Callback:
    """A block's Python work called from the C loop.  An exception cannot cross C, so it
    is kept, the loop stops at that op, and ``fail`` raises it again: the same error,
    at the same step, as in the Python executor.  Ctrl-C and SIGTERM raise within
    the function too (Python runs its signal handlers there) and stop the run alike."""

    def __init__(self, function):
        self.function, self.error = function, None
        self.pointer = _CALL_FN(self._call)

    def _call(self, k):
        try:
            self.function(k)
        except BaseException as e:  # noqa: BLE001 - raised again by fail, outside C
            self.error = e
            return _FMI2_ERROR
        return 0

    def fail(self, what, k, status):
        error, self.error = self.error, None
        raise error


def _function(ctypes_function):
    """The address of a function fmpy loaded, for the C loop to call directly."""
    return ctypes.cast(ctypes_function, ctypes.c_void_p).value
