"""Model Exchange FMUs (FMI 2.0 and 3.0) as blocks: the master integrates them.

``FmuMeBlock`` holds its inputs over each communication step [t_k, t_k + h] and
integrates the FMU's continuous states across it with a stated solver, handling its
events the way the standard lays out (and ``fmpy.simulate_fmu`` does):

- **time events**: the integration stops at the FMU's ``nextEventTime``;
- **state events**: the solver stops where an event indicator changes sign;
- **step events**: ``completedIntegratorStep`` after each solver step (where the FMU
  needs it) may ask for Event Mode;

then Event Mode, the discrete-state iteration (``newDiscreteStates`` /
``updateDiscreteStates``), Continuous-Time Mode again and a solver restart.  An FMU that
asks to terminate ends the run cleanly (``FmuTerminated``).

Solvers (``Solver``):

- ``"cvode"``: fmpy's SUNDIALS CVODE (BDF, dense Newton), relative tolerance ``rtol``
  and absolute tolerance ``rtol`` times each state's nominal, root finding on the event
  indicators;
- ``"rk4"``: classical Runge-Kutta with equal internal steps of at most ``max_step`` [s]
  per stretch between events, a state event located by bisection of the step to
  ``1e-12`` s: no tolerance-driven choice, so its bits repeat on any machine with the
  same libm.

Continuous inputs are set in Continuous-Time Mode at each communication point.  The
standard lets discrete inputs (and every Integer, Boolean or Enumeration input) be set in
Event Mode only: where one of them changes, the block enters Event Mode at that point,
sets them, iterates the discrete states and restarts the solver, as an input event.
"""
import ctypes
import math
from dataclasses import dataclass

import numpy as np

from .base import FmuBlockBase, FmuError, declares_feedthrough, read_fmu, variable
from .errors import FmuTerminated, end_message, reached

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


@dataclass(frozen=True)
class Solver:
    """How a Model Exchange block integrates: ``kind`` "cvode" (``rtol``) or "rk4"
    (``max_step`` [s])."""

    kind: str = "cvode"
    rtol: float = 1e-6
    max_step: float = 1e-3

    def __post_init__(self):
        if self.kind not in ("cvode", "rk4"):
            raise ValueError(f"solver = {self.kind!r}; valid: 'cvode', 'rk4'.")
        for name in ("rtol", "max_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float))
                                               and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r}; give a positive number.")

    def describe(self):
        """What a trace's metadata records of the solver."""
        return (f"cvode (fmpy's SUNDIALS CVODE, BDF), rtol = {self.rtol:g}, atol = rtol x "
                f"nominal" if self.kind == "cvode" else
                f"rk4 (fixed step), max_step = {self.max_step:g} s, state events by "
                f"bisection to 1e-12 s")


class FmuMeBlock(FmuBlockBase):
    """A Model Exchange FMU (FMI 2.0 or 3.0) integrated by the master (module docstring).

    Parameters: those of ``cosim.fmi.base.FmuBlockBase``, and ``solver`` (a ``Solver``).
    Every port goes through fmpy's typed calls, in the Python executor.
    """

    FAST_TYPE = None  # no raw calls: every port is typed

    def __init__(self, name, path, solver=Solver(), **options):
        self.solver = solver
        super().__init__(name, path, **options)

    def _open(self, path, name):
        md = read_fmu(path, versions=("2.0", "3.0"))
        if md.fmiVersion == "2.0":
            from .base import _PORT_TYPES
            from .fmi2 import Instance
            self.TYPED_PORTS, self.FMI_PREFIX, self._fmi3 = _PORT_TYPES, "fmi2", False
            return Instance(path, "ModelExchange", instance_name=name)
        from .fmi3 import Instance3, _FLOAT64_AND_TYPED
        self.TYPED_PORTS, self.FMI_PREFIX, self._fmi3 = _FLOAT64_AND_TYPED, "fmi3", True
        return Instance3(path, instance_name=name, interface="ModelExchange")

    def _check_port_type(self, port, name, var):
        if var.type not in self.TYPED_PORTS or getattr(var, "dimensions", None):
            raise FmuError(f"{self.name}: port '{port}' ('{name}') is {var.type}; ports must "
                           f"be scalars of type {', '.join(self.TYPED_PORTS)}.")

    def _bind(self, md):
        self._bind_typed(md)
        self.feedthrough = declares_feedthrough(md, [self.variable_name(p) for p in self.outputs])
        self.nx, self.nz = md.numberOfContinuousStates, md.numberOfEventIndicators
        self._needs_step_call = md.modelExchange.needsCompletedIntegratorStep or self._fmi3
        discrete = {i for i, port in enumerate(self.inputs) if _is_discrete(
            variable(md, self.variable_name(port)))}
        self._continuous_inputs, self._discrete_inputs = (
            _only(self.typed_inputs, discrete, keep) for keep in (False, True))
        self._discrete = np.array(sorted(discrete), dtype=int)
        self._last_discrete = None

    def initialize(self, h, n_steps, start_time=0.0):
        self._h, self._t0 = h, start_time
        self.instance.initialize(self.start_values, start_time=start_time)
        fmu = self.instance.fmu
        self._step = (start_time, start_time + h)
        self._discrete_iteration(start_time, "initialization")
        fmu.enterContinuousTimeMode()
        self._integrator = _INTEGRATORS[self.solver.kind](self, start_time)

    def _fail(self, what, k, status):
        raise FmuError(f"{self.name}: {what} returned status {status} at t = "
                       f"{self._time(k):.6g} s. The run stopped there; the trace so far is "
                       f"kept.\n{self.instance.log.text()}")

    def _write_ops(self, program):
        program.call(self._write_inputs)

    def _write_inputs(self, k):
        """Continuous inputs now; discrete ones, where they changed, in Event Mode."""
        self._write_groups(k, self._continuous_inputs)
        values = self._u_fmu[self._discrete]
        if not self._discrete.size or (self._last_discrete is not None
                                       and np.array_equal(values, self._last_discrete)):
            return
        fmu, t = self.instance.fmu, self._time(k)
        with self.instance.errors(f"{self.name}: an input event at t = {t:.6g} s"):
            fmu.enterEventMode()
            self._write_groups(k, self._discrete_inputs)
            self._discrete_iteration(t, "an input event")
            fmu.enterContinuousTimeMode()
        self._integrator.reset(t)
        self._last_discrete = values.copy()

    def _read_ops(self, program):
        program.call(self._read_typed)

    def _step_ops(self, program):
        program.call(self._integrate)

    def _integrate(self, k):
        """Integrate from t_k to t_k+1 with the inputs held, handling every event."""
        t, end = self._step = self._time(k), self._time(k + 1)
        fmu = self.instance.fmu
        with self.instance.errors(f"{self.name}: integrating from t = {t:.6g} s"):
            while end - t > 1e-12 * max(1.0, abs(end)):
                # a next event time not after t (an FMU that ignores the start time) would
                # send the integration back in time: it is no time event
                pending = self._next_event is not None and self._next_event > t
                target = min(end, self._next_event) if pending else end
                state_event, t = self._integrator.step(t, target)
                fmu.setTime(t)
                step_event = False
                if self._needs_step_call:
                    step_event, terminate = fmu.completedIntegratorStep()
                    if terminate:
                        self._terminated(t, "completedIntegratorStep")
                time_event = (pending
                              and abs(t - self._next_event) <= 1e-12 * max(1.0, abs(t)))
                if state_event or step_event or time_event:
                    fmu.enterEventMode()
                    self._discrete_iteration(t, "an event")
                    fmu.enterContinuousTimeMode()
                    self._integrator.reset(t)

    def _discrete_iteration(self, t, what):
        """Event Mode's iteration until the discrete states settle; sets _next_event."""
        fmu = self.instance.fmu
        update = fmu.updateDiscreteStates if self._fmi3 else fmu.newDiscreteStates
        more = True
        while more:
            more, terminate, _, _, defined, next_time = update()
            if terminate:
                self._terminated(t, what)
        self._next_event = next_time if defined else None

    def _terminated(self, t, what):
        start, end = self._step
        raise FmuTerminated(end_message(self.name, f"at t = {t:.6g} s, in {what}", start, end,
                                        reached(t, end)), reached_end=reached(t, end))

    def close(self):
        self._integrator = None  # CVODE's memory before the instance
        super().close()


def _is_discrete(v):
    """Whether the standard lets input ``v`` be set in Event Mode only."""
    return v.type not in ("Real", "Float32", "Float64") or v.variability in ("discrete",
                                                                              "tunable")


def _only(groups, indices, inside):
    """``groups`` ({type: (port indices, vrs)}) kept to the ports in (or not in) ``indices``."""
    out = {}
    for kind, (ports, vrs) in groups.items():
        keep = [j for j, i in enumerate(ports) if (int(i) in indices) == inside]
        if keep:
            out[kind] = (np.array([ports[j] for j in keep]), [vrs[j] for j in keep])
    return out


class _Callbacks:
    """The FMU's continuous part as numpy arrays: x, dx/dt, event indicators, nominals."""

    def __init__(self, block):
        fmu, self.block = block.instance.fmu, block
        self.nx, self.nz = block.nx, block.nz
        self.fmu = fmu
        self.derivatives = (fmu.getContinuousStateDerivatives if block._fmi3
                            else fmu.getDerivatives)

    def x(self):
        out = np.zeros(self.nx)
        if self.nx:
            self.fmu.getContinuousStates(out.ctypes.data_as(_DOUBLE_P), self.nx)
        return out

    def set_x(self, x):
        if self.nx:
            x = np.ascontiguousarray(x, dtype=float)
            self.fmu.setContinuousStates(x.ctypes.data_as(_DOUBLE_P), self.nx)

    def f(self, t, x):
        self.fmu.setTime(t)
        self.set_x(x)
        out = np.zeros(self.nx)
        if self.nx:
            self.derivatives(out.ctypes.data_as(_DOUBLE_P), self.nx)
        return out

    def z(self):
        out = np.zeros(self.nz)
        if self.nz:
            self.fmu.getEventIndicators(out.ctypes.data_as(_DOUBLE_P), self.nz)
        return out


class _RK4:
    """Fixed-step RK4 between events; a sign change of an event indicator within a step
    is located by bisection of that step's length."""

    def __init__(self, block, t):
        self.fmu, self.max_step = _Callbacks(block), block.solver.max_step

    def reset(self, t):
        pass  # nothing is carried across an event

    def _rk4(self, t, x, dt):
        f = self.fmu.f
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _at(self, t, x):
        self.fmu.fmu.setTime(t)
        self.fmu.set_x(x)
        return self.fmu.z()

    def step(self, t, target):
        """(state event found, time reached): integrate from t towards ``target``."""
        x = self.fmu.x()
        z = self.fmu.z()
        n = max(1, math.ceil((target - t) / self.max_step - 1e-9))
        dt = (target - t) / n
        for i in range(n):
            start = t + i * dt
            x1 = self._rk4(start, x, dt)
            z1 = self._at(start + dt, x1)
            if np.any((z > 0) != (z1 > 0)):
                return True, self._locate(start, x, z, dt)
            x, z = x1, z1
        return False, target

    def _locate(self, start, x, z, dt):
        """The end of the shortest step from ``start`` over which an indicator changes
        sign, to 1e-12 s; the FMU is left at that point's state (past the crossing)."""
        lo, hi = 0.0, dt
        while hi - lo > 1e-12:
            mid = 0.5 * (lo + hi)
            if np.any((z > 0) != (self._at(start + mid, self._rk4(start, x, mid)) > 0)):
                hi = mid
            else:
                lo = mid
        self._at(start + hi, self._rk4(start, x, hi))
        return start + hi


class _Cvode:
    """fmpy's CVODE with root finding, inputs held (its input hook does nothing)."""

    class _HeldInputs:
        def apply(self, *args, **kwargs):
            pass  # the block set the inputs for the whole communication step

    def __init__(self, block, t):
        from fmpy.sundials import CVodeSolver
        fmu, self.block = block.instance.fmu, block
        derivatives = (fmu.getContinuousStateDerivatives if block._fmi3 else fmu.getDerivatives)
        self.solver = CVodeSolver(
            nx=block.nx, nz=block.nz, get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates, get_dx=derivatives, get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=self._HeldInputs(), startTime=t, maxStep=block._h,
            relativeTolerance=block.solver.rtol, maxNumSteps=100_000)

    def reset(self, t):
        self.solver.reset(t)

    def step(self, t, target):
        state_event, _, reached = self.solver.step(t, target)
        return state_event, reached


_INTEGRATORS = {"cvode": _Cvode, "rk4": _RK4}
