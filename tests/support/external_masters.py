"""Three independent FMI masters the tests run our FMUs in, with plain connections only.

- libcosim (DNV, C++; PyPI ``libcosimpy``): its fixed-step algorithm, Jacobi; also
  from an SSP package (``run_libcosim_ssp``).
- ecos (C++; PyPI ``ecospy``): its fixed-step algorithm, Jacobi.
- OMSimulator (OpenModelica, C++; built from its sources, the ``OMSimulator``
  executable on the PATH): a weakly coupled system with its fixed-step master
  ``oms-ma``, through a Lua script (``run_omsimulator``) or from an SSP package
  (``run_omsimulator_ssp``).  It keeps time as a running sum and cuts the last
  step to reach the stop time.

libcosim and ecos read every FMU's outputs at t_k, after its previous
``fmi2DoStep``, set the connected inputs from them, and step every FMU to t_k + h.
OMSimulator propagates the outputs through the connections in dependency order
within a step, as our Gauss-Seidel coupling does.  Nothing moves a value by hand.
Each runner takes ``{instance: fmu path}``, connections ``[("a.out", "b.in")]``, start
values ``{"instance.variable": value}`` and the variables to record, and returns their
values at t_k = k h, k = 0..N, as an array (N + 1, len(record)).  An FMU error raises
``RuntimeError`` with the FMU's message.
"""
import contextlib
import csv
import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def load_ecospy():
    """ecospy, after loading the libtbb.so.12 it links against from this environment
    (the PyPI wheel ``tbb`` of the test extra puts it in sys.prefix/lib), so no system
    package is needed."""
    ctypes.CDLL(os.path.join(sys.prefix, "lib", "libtbb.so.12"), mode=ctypes.RTLD_GLOBAL)
    import ecospy
    return ecospy


def run_libcosim(fmus, connections, h, n_steps, record, start_values=None):
    """libcosim's time is integer ns: it steps from (k h_ns) 1e-9 by (t_k+1 - t_k), which
    differs from h by a few ulps."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy._internal import get_last_error_message

    log_output_level(CosimLogLevel.WARNING)  # its default, debug, floods stdout
    h_ns = round(h * 1e9)
    execution = CosimExecution.from_step_size(step_size=h_ns)
    index, refs = {}, {}
    for name, path in fmus.items():
        index[name] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(path),
                                                                instance_name=name))
        refs[name] = {v.name.decode(): v.reference for v in execution.slave_variables(index[name])}

    def ref(qualified):
        name, variable = qualified.split(".", 1)
        return index[name], refs[name][variable]
    for src, dst in connections:
        assert execution.connect_real_variables(*ref(src), *ref(dst)) == 0, (src, dst)
    for qualified, value in (start_values or {}).items():
        assert execution.real_initial_value(*ref(qualified), float(value)), qualified
    # A time series holds step 0 (initialization) and one sample per step; with no
    # buffer size it keeps only the last 10000.
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    execution.add_observer(observer=observer)
    for qualified in record:
        observer.start_time_series(*ref(qualified), CosimVariableType.REAL)
    if not execution.step(n_steps):  # False on an FMU error; it does not raise
        t = execution.status().current_time * 1e-9
        raise RuntimeError(f"libcosim stopped at t = {t:.6g} s: {get_last_error_message()}")
    return np.column_stack([_samples(observer, *ref(q), n_steps, h_ns) for q in record])


def run_libcosim_ssp(package, n_steps, record):
    """An SSP package in libcosim, its step from the package (``from_ssp_file`` reads the OSP
    FixedStepAlgorithm annotation); returns ``record``'s values at k = 0..n_steps as in
    ``run_libcosim``."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(package))
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    observer = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    execution.add_observer(observer=observer)
    ends = [q.split(".", 1) for q in record]
    for name, variable in ends:
        observer.start_time_series(index[name], refs[name][variable], CosimVariableType.REAL)
    if not execution.step(1):
        raise RuntimeError(f"libcosim stopped in its first step: {get_last_error_message()}")
    h_ns = execution.status().current_time
    if not execution.step(n_steps - 1):
        t = execution.status().current_time * 1e-9
        raise RuntimeError(f"libcosim stopped at t = {t:.6g} s: {get_last_error_message()}")
    return np.column_stack([_samples(observer, index[n], refs[n][v], n_steps, h_ns)
                            for n, v in ends])


def _samples(observer, slave, reference, n_steps, h_ns):
    """The n_steps + 1 samples of one variable, checked to be steps 0..n at k h.

    Read through the C function: libcosimpy 0.0.6's ``time_series_real_samples``
    shortens its result by the number of zero step numbers, which drops the last
    sample when step 0 is included.
    """
    from libcosimpy._internal import libcosimc, wrap_function
    get = wrap_function(libcosimc(), "cosim_observer_slave_get_real_samples", ctypes.c_int64,
                        [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64,
                         ctypes.c_size_t, ctypes.POINTER(ctypes.c_double),
                         ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_int64)])
    n = n_steps + 1
    values, steps, times = (ctypes.c_double * n)(), (ctypes.c_int64 * n)(), (ctypes.c_int64 * n)()
    got = get(ctypes.cast(observer.ptr(), ctypes.c_void_p), slave, reference, 0, n, values,
              steps, times)
    assert got == n, f"libcosim returned {got} samples of {n}"
    assert np.array_equal(np.frombuffer(steps, np.int64), np.arange(n))
    assert np.array_equal(np.frombuffer(times, np.int64), np.arange(n) * h_ns)
    return np.frombuffer(values).copy()


def run_ecos(fmus, connections, h, n_steps, record, start_values=None):
    """ecos does not stop on an FMU's fmi2Error: the FMU's outputs freeze and its message
    shows only in ecos's debug log on stdout.  So the log is captured, and a step whose
    log holds "fmi2Error" raises."""
    ecospy = load_ecospy()
    structure = ecospy.EcosSimulationStructure()
    for name, path in fmus.items():
        structure.add_model(name, str(path))
    for src, dst in connections:  # ecos names variables "instance::variable"
        structure.make_real_connection(src.replace(".", "::", 1), dst.replace(".", "::", 1))
    if start_values:
        structure.add_parameter_set("start", {k.replace(".", "::", 1): float(v)
                                              for k, v in start_values.items()})
    names = [q.replace(".", "::", 1) for q in record]
    out = np.empty((n_steps + 1, len(record)))
    with _stdout_log() as new_log:
        ecospy.EcosLib.set_log_level("debug")
        try:
            with ecospy.EcosSimulation(structure=structure, step_size=h) as sim:
                assert sim.init(parameter_set="start" if start_values else None)
                for k in range(n_steps + 1):
                    out[k] = [sim.get_real(v) for v in names]
                    if k < n_steps:
                        sim.step()
                        text = new_log()
                        if "fmi2Error" in text:
                            raise RuntimeError(f"ecos: an FMU returned fmi2Error in the step "
                                               f"from t = {k * h:.6g} s:\n{text.strip()}")
                sim.terminate()
        finally:
            ecospy.EcosLib.set_log_level("info")
    return out


@contextlib.contextmanager
def _stdout_log():
    """Send file descriptor 1 to a temporary file; yields a function returning what was
    written since its last call."""
    sys.stdout.flush()
    saved, log = os.dup(1), tempfile.TemporaryFile()
    os.dup2(log.fileno(), 1)
    seen = [0]

    def new_text():
        log.seek(seen[0])
        data = log.read()
        seen[0] += len(data)
        return data.decode(errors="replace")
    try:
        yield new_text
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        log.close()


def omsimulator():
    """The path of the OMSimulator executable on the PATH, or None."""
    return shutil.which("OMSimulator")


def run_omsimulator(fmus, connections, h, n_steps, record, start_values=None, folder=None):
    """The FMUs as a weakly coupled system ``model.root`` of OMSimulator, stepped by its
    fixed-step master at h to n_steps h, through its Lua scripting."""
    folder = Path(folder or tempfile.mkdtemp(prefix="oms-"))
    root = "model.root"
    lines = ['oms_setCommandLineOption("--suppressPath=true")', 'oms_newModel("model")',
             f'oms_addSystem("{root}", oms_system_wc)']
    lines += [f'oms_addSubModel("{root}.{name}", "{Path(path).resolve()}")'
              for name, path in fmus.items()]
    lines += [f'oms_addConnection("{root}.{a}", "{root}.{b}")' for a, b in connections]
    lines += [f'oms_setFixedStepSize("{root}", {h!r})', f'oms_setStopTime("model", {n_steps * h!r})',
              'oms_setResultFile("model", "result.csv")', 'oms_instantiate("model")']
    lines += [f'oms_setReal("{root}.{q}", {float(v)!r})' for q, v in (start_values or {}).items()]
    lines += ['oms_initialize("model")', 'oms_simulate("model")', 'oms_terminate("model")',
              'oms_delete("model")']
    (folder / "run.lua").write_text("\n".join(lines) + "\n")
    _omsimulator(["run.lua"], folder)
    return _omsimulator_rows(folder / "result.csv", f"{root}.", record, n_steps)


def run_omsimulator_ssp(package, h, n_steps, record, folder=None):
    """An SSP package run by ``OMSimulator package.ssp --stopTime=...``, its step from the
    package's ``oms:FixedStepMaster`` annotation.  The stop time must be given: the
    command line's (default 1 s) replaces the package's DefaultExperiment."""
    folder = Path(folder or tempfile.mkdtemp(prefix="oms-"))
    stop = n_steps * h
    _omsimulator([str(Path(package).resolve()), f"--stopTime={stop!r}",
                  "--resultFile=result.csv"], folder)
    return _omsimulator_rows(folder / "result.csv", f"{Path(package).stem}.", record, n_steps,
                             nested=True)


def _omsimulator(arguments, folder):
    """Run OMSimulator in ``folder``; RuntimeError with its log when it reports an error."""
    result = subprocess.run([omsimulator(), *arguments], cwd=folder, capture_output=True,
                            text=True, timeout=1800)
    log = result.stdout + result.stderr
    if result.returncode != 0 or "error:" in log:
        raise RuntimeError(f"OMSimulator {' '.join(arguments)} failed (exit "
                           f"{result.returncode}):\n{log[-4000:]}")


def _omsimulator_rows(path, prefix, record, n_steps, nested=False):
    """The recorded variables at t_k, k = 0..n_steps, from OMSimulator's result CSV.

    It writes two rows at a communication point (before and after the step's
    propagation); the last of each time holds the point's values."""
    with open(path) as f:
        rows = csv.reader(f)
        header = [name.strip('"') for name in next(rows)]
        values = np.array([[float(x) for x in row] for row in rows])
    # a package's root system is named after the package too: "<model>.<system>.<var>"
    names = {(n.split(".", 2)[2] if nested else n.removeprefix(prefix)): i
             for i, n in enumerate(header) if n != "time"}
    time = values[:, 0]
    last = np.r_[time[1:] != time[:-1], True]
    values = values[last]
    if len(values) != n_steps + 1:
        raise RuntimeError(f"{path}: {len(values)} communication points, expected "
                           f"{n_steps + 1} (OMSimulator ended at t = {values[-1, 0]} s)")
    return np.column_stack([values[:, names[q]] for q in record])
