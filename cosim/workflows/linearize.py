"""Linearization of an FMU through its Model Exchange interface.

This is the "true" linear model of a plant: the closed-loop analysis of the
paper's Sec. V needs it, and taking it from the FMU keeps the physics in one
place, the C model.
"""
from dataclasses import dataclass

import numpy as np

from controllers.model import Model
from traces.naming import split_port

from ..fmi.base import port_unit
from ..fmi.base import FmuError, read_fmu
from ..fmi.fmi2 import Instance
from ..files.study import Study, for_plant, port_names
from ..files.system import mapping_variable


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


class NoLinearization(ValueError):
    """The system gives no exact linear model to compare with: the message says why."""


def true_model(plant, ts, parameters=None):
    """The plant's exact linear model at ``ts`` [s], from the FMU's linearization.

    A and B are the ZOH discretization of the Model Exchange Jacobians at the
    initial (equilibrium) state.  The accelerations are taken as the second
    derivative of the positions, C_acc = C_pos A_c^2 and D_acc = C_pos A_c B_c
    (the positions have relative degree two, C_pos B_c = 0), which for the
    linkage is exactly the linearized rotation (6.14) of (acc_n, acc_t).  Ports
    are in the system's units: the plant block's mapping (port = scale * variable
    + offset) scales B's columns and C's rows, and the rest input is port 0.

    Parameters
    ----------
    plant : str, cosim.files.study.Study or cosim.files.system.System
        The name of a bundled plant (its study, ``cosim.files.study.for_plant``), a study,
        or a system file with an [identification] table: the FMU block whose outputs
        its ``positions`` are must also own its ``excite`` inputs and offer Model
        Exchange.
    ts : float
        Sample time [s].
    parameters : dict, optional
        FMU parameters over the plant block's.

    Raises
    ------
    NoLinearization
        No positions, ports on other blocks, or an FMU without Model Exchange.
    """
    study = for_plant(plant) if isinstance(plant, str) else plant
    system = study.experiment if isinstance(study, Study) else study
    table = system.identification or {}
    block, excite, positions = _plant_ports(system, table)
    spec, fmu = system.blocks[block], system.file_of(block)
    md = read_fmu(fmu)
    if md.modelExchange is None:
        raise NoLinearization(f"{fmu.name} offers no Model Exchange, so there is no exact "
                              f"linearization to compare with.")
    parameters = {**spec.get("parameters", {}), **(parameters or {})}
    mapped = [mapping_variable(system, block, port) for port in port_names(excite)]
    inputs = [entry[:3] for entry in mapped]
    outputs = [mapping_variable(system, block, port)[:3] for port in port_names(positions)]
    lin = linearize(fmu, inputs=[v for v, _, _ in inputs], outputs=[v for v, _, _ in outputs],
                    parameters=parameters, u0={v: -offset / scale for v, scale, offset in inputs})
    name = fmu.stem
    if np.max(np.abs(lin.dx0)) > 1e-9:
        raise ValueError(f"true_model: {name} is not at an equilibrium at its initial state "
                         f"(|dx/dt| = {np.max(np.abs(lin.dx0)):.3g}); linearize at rest.")
    B_c = lin.B / np.array([scale for _, scale, _ in inputs])
    C_pos = np.array([scale for _, scale, _ in outputs])[:, None] * lin.C
    relative = np.max(np.abs(C_pos @ B_c)) / max(1.0, np.max(np.abs(C_pos @ lin.A @ B_c)))
    if relative > 1e-8:
        raise ValueError(f"true_model: the positions of {name} respond directly to u "
                         f"(|C_pos B| = {relative:.3g}); the acceleration model needs relative "
                         f"degree two.")
    from controllers.zoh import c2d
    A, B = c2d(lin.A, B_c, ts)
    return Model(ts, A, B, C_pos @ lin.A @ lin.A, C_pos @ lin.A @ B_c, C_pos,
                 inputs=port_names(excite), outputs=port_names(table["accelerations"]),
                 positions=port_names(positions),
                 provenance={"source": f"linearization of {fmu.name}", "states": lin.states,
                             "input_units": [port_unit(md, entry, block) for entry in mapped],
                             "discretization": "ZOH, block-matrix exponential",
                             "parameters": parameters})


def _plant_ports(system, table):
    """(plant block, excite ports, position ports) of an [identification] table."""
    positions, excite = list(table.get("positions") or []), list(table.get("excite") or [])
    if not positions:
        raise NoLinearization(f"{system.path.name} names no positions in [identification], so "
                              f"there is no exact linear model of the accelerations.")
    block = split_port(positions[0])[0]
    others = [p for p in positions + excite if split_port(p)[0] != block]
    if others or system.blocks[block].get("type", "fmu") != "fmu":
        raise NoLinearization(f"{system.path.name}: the exact linear model is an FMU's, whose "
                              f"outputs the positions and whose inputs the excited ports are; "
                              f"{', '.join(others) or block} are not those of one FMU block.")
    return block, excite, positions
