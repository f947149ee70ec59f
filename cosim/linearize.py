"""Linearization of an FMU through its Model Exchange interface.

This is the "true" linear model of a plant: the closed-loop analysis of the
paper's Sec. V needs it, and taking it from the FMU keeps the physics in one
place, the C model.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.model import Model
from .fmi import FmuError, Instance, read_fmu, variable
from .study import Study, for_plant, port_names


@dataclass
class Linearization:
    """Continuous-time ``x' = A x + B u``, ``y = C x + D u`` about an operating point.

    Shapes are ``A (n, n)``, ``B (n, m)``, ``C (p, n)``, ``D (p, m)``; the names
    give the order of states, inputs and outputs, in the FMU's units (SI).
    ``x0``, ``u0`` are the operating point, ``y0`` the outputs and ``dx0`` the
    state derivative there (zero at an equilibrium).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: list
    inputs: list
    outputs: list
    x0: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    dx0: np.ndarray


def linearize(fmu, inputs=None, outputs=None, parameters=None, u0=None, x0=None,
              relative_step=1e-5):
    """Linearize an FMU by central differences through Model Exchange.

    Parameters
    ----------
    fmu : str or Path
        An FMI 2.0 FMU that offers Model Exchange.
    inputs, outputs : list of str, optional
        Variable names; by default all inputs and all outputs, in the FMU's order.
    parameters : dict, optional
        Parameter values, e.g. ``{"theta1_dev0": 0.1}``.  The states after
        initialization are the operating point unless ``x0`` is given.
    u0 : dict, optional
        Input values at the operating point (default: the inputs' start values).
    x0 : array_like, optional
        State vector at the operating point, in the FMU's state order.
    relative_step : float
        Perturbation of variable ``j`` is ``relative_step * max(1, |v_j|)``.  The
        truncation error is O(step^2); the default balances it against rounding
        (about 1e-10 relative for smooth models).

    Returns
    -------
    Linearization
    """
    with Instance(fmu, "ModelExchange", instance_name="linearize") as inst:
        md = inst.md
        inputs = inputs or [v.name for v in md.modelVariables if v.causality == "input"]
        outputs = outputs or [v.name for v in md.modelVariables if v.causality == "output"]
        states = [d.variable.derivative.name for d in md.derivatives]
        u_vr = [inst.vr(n) for n in inputs]
        y_vr = [inst.vr(n) for n in outputs]
        n, fmu_ = len(states), inst.fmu

        inst.initialize({**(parameters or {}), **(u0 or {})})
        with inst.errors("entering continuous-time mode"):
            fmu_.newDiscreteStates()
            fmu_.enterContinuousTimeMode()
        x_op = np.empty(n)
        with inst.errors("fmi2GetContinuousStates"):
            fmu_.getContinuousStates(x_op.ctypes.data_as(_double_p()), n)
        if x0 is not None:
            x_op = np.asarray(x0, dtype=float).copy()
            if x_op.shape != (n,):
                raise FmuError(f"x0 has shape {x_op.shape}; {md.modelName} has {n} states: "
                               f"{', '.join(states)}.")
        u_op = np.array(inst.get(inputs), dtype=float)

        def evaluate(x, u):
            dx = np.empty(n)
            with inst.errors("evaluating the model"):
                fmu_.setContinuousStates(x.ctypes.data_as(_double_p()), n)
                fmu_.setReal(u_vr, list(u))
                fmu_.getDerivatives(dx.ctypes.data_as(_double_p()), n)
                y = np.array(fmu_.getReal(y_vr))
            return dx, y

        dx0, y0 = evaluate(x_op, u_op)
        A, C = _jacobian(lambda dxs: evaluate(x_op + dxs, u_op), n, x_op, relative_step)
        B, D = _jacobian(lambda dus: evaluate(x_op, u_op + dus), len(inputs), u_op,
                         relative_step)
    return Linearization(A, B, C, D, states, list(inputs), list(outputs), x_op, u_op, y0, dx0)


def _jacobian(f, m, at, relative_step):
    """Central-difference Jacobians of both outputs of ``f`` w.r.t. an m-vector."""
    columns = []
    for j in range(m):
        e = np.zeros(m)
        e[j] = relative_step * max(1.0, abs(at[j]))
        (fp, gp), (fm, gm) = f(e), f(-e)
        columns.append(((fp - fm) / (2 * e[j]), (gp - gm) / (2 * e[j])))
    first = np.column_stack([c[0] for c in columns]) if columns else None
    second = np.column_stack([c[1] for c in columns]) if columns else None
    return first, second


def _double_p():
    from ctypes import POINTER, c_double
    return POINTER(c_double)


def _units(fmu, names):
    """The units of the FMU's variables ``names``, as its model description gives them."""
    md = read_fmu(fmu)
    units = []
    for name in names:
        v = variable(md, name)
        units.append(v.unit or (v.declaredType.unit if v.declaredType else None) or "1")
    return units


def true_model(plant, ts, parameters=None):
    """The plant's exact linear model at ``ts`` [s], from the FMU's linearization.

    A and B are the ZOH discretization of the Model Exchange Jacobians at the
    initial (equilibrium) state.  The accelerations are taken as the second
    derivative of the positions, C_acc = C_pos A_c^2 and D_acc = C_pos A_c B_c
    (the positions have relative degree two, C_pos B_c = 0), which for the
    linkage is exactly the linearized rotation (6.14) of (acc_n, acc_t).

    Parameters
    ----------
    plant : str or cosim.study.Study
        A study, or the name of a bundled plant (its study, ``cosim.study.for_plant``):
        its plant FMU, parameters, positions and the names of its accelerations.
    ts : float
        Sample time [s].
    parameters : dict, optional
        FMU parameters over the study's.
    """
    study = plant if isinstance(plant, Study) else for_plant(plant)
    name, fmu = study.plant, study.plant_fmu()
    parameters = {**study.plant_parameters(), **(parameters or {})}
    variables, scales = zip(*study.plant_variables(study.positions))
    lin = linearize(fmu, outputs=list(variables), parameters=parameters)
    if np.max(np.abs(lin.dx0)) > 1e-9:
        raise ValueError(f"true_model: {name} is not at an equilibrium at its initial state "
                         f"(|dx/dt| = {np.max(np.abs(lin.dx0)):.3g}); linearize at rest.")
    C_pos = np.asarray(scales)[:, None] * lin.C
    relative = np.max(np.abs(C_pos @ lin.B)) / max(1.0, np.max(np.abs(C_pos @ lin.A @ lin.B)))
    if relative > 1e-8:
        raise ValueError(f"true_model: the positions of {name} respond directly to u "
                         f"(|C_pos B| = {relative:.3g}); the acceleration model needs relative "
                         f"degree two.")
    from controllers.zoh import c2d  # here: scipy.linalg costs every command 0.35 s to import
    A, B = c2d(lin.A, lin.B, ts)
    return Model(ts, A, B, C_pos @ lin.A @ lin.A, C_pos @ lin.A @ lin.B, C_pos,
                 inputs=lin.inputs, outputs=port_names(study.accelerations),
                 positions=port_names(study.positions),
                 provenance={"source": f"linearization of {Path(fmu).name}", "states": lin.states,
                             "input_units": _units(fmu, lin.inputs),
                             "discretization": "ZOH, block-matrix exponential",
                             "parameters": parameters})
