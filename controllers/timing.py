"""When the accelerometer sample is taken: the design's timing and the master's coupling.

The paper's (2.8) reads the sample y_acc(k) = C_acc x(k) + D_acc u(k): it already
holds the torque u(k) computed from it.  That is true only in a master that sets
the plant's input before it reads the plant's output within a step
(Gauss-Seidel, our master's default).  A digital controller on hardware
samples, computes, then actuates, and the standard FMI masters (libcosim, ecos,
``fmpy.ssp``) couple Jacobi-style: they read every output at t_k before any
input of step k is set.  There the sample holds the previous torque,

    y_acc(k) = C_acc x(k) + D_acc u(k-1).

That is an ordinary plant without feedthrough once it is augmented with the
previous input (``with_input_delay``):

    x_a = [x; u(k-1)],   x_a(k+1) = [A 0; 0 0] x_a + [B; I] u(k),
    y_acc(k) = [C_acc D_acc] x_a(k),   y_pos(k) = [C_pos 0] x_a(k).

Timings (what a design assumes) and couplings (what a master does):

- timing ``"delayed"``: the design model is ``with_input_delay(model)``; exact
  under ``"jacobi"`` coupling, and the default;
- timing ``"paper"``: (2.8) as printed; exact under ``"gauss-seidel"``.

A sample can be older still.  Under Jacobi coupling every block between the plant and
the controller adds a step: with the rotation (6.14) as a block or FMU of its own (as in
the bundled system files and the SSP packages) the controller sees the rotation's output
of the previous step, y_acc(k-1) = C_acc x(k-1) + D_acc u(k-2), 2 steps old
(``with_output_delay``).  The analysis and the robustness report cover the three ages,
``SAMPLINGS``: 0 (``"gauss-seidel"``), 1 (``"jacobi"``) and 2 (``"jacobi-rotation-block"``).
"""
import numpy as np

from controllers.model import Model

#: [s] The paper's sample time (Sec. VIII): its weights' and controllers', and the
#: master's step where no system or study file gives one.
TS_PAPER = 1e-4
TIMINGS = ("delayed", "paper")
COUPLINGS = ("gauss-seidel", "jacobi")
#: what the analysis covers: the couplings, and Jacobi with a block between the plant and
#: the controller; by the age of the sample the controller sees [steps]
SAMPLE_AGE = {"gauss-seidel": 0, "jacobi": 1, "jacobi-rotation-block": 2}
SAMPLINGS = tuple(SAMPLE_AGE)
DEFAULT_TIMING = "delayed"
#: the coupling in which each timing's design model is exact
NOMINAL_COUPLING = {"delayed": "jacobi", "paper": "gauss-seidel"}


def check(value, valid, what):
    """``value`` if it is one of ``valid``, else a ValueError naming ``what`` and the choices."""
    if value not in valid:
        raise ValueError(f"{what} {value!r} is unknown; choose one of {', '.join(valid)}.")
    return value


def with_input_delay(model):
    """``model`` as sampled one step after its input: the augmented model above.

    Parameters
    ----------
    model : controllers.model.Model
        n states, m inputs, p accelerations, q positions.

    Returns
    -------
    controllers.model.Model
        n + m states, D_acc = 0, the same names, sample time and offset.
    """
    n, m = model.n_states, model.B.shape[1]
    A = np.block([[model.A, np.zeros((n, m))], [np.zeros((m, n + m))]])
    B = np.vstack([model.B, np.eye(m)])
    C_pos = np.hstack([model.C_pos, np.zeros((model.C_pos.shape[0], m))])
    return Model(model.ts, A, B, np.hstack([model.C_acc, model.D_acc]),
                 np.zeros_like(model.D_acc), C_pos, inputs=model.inputs, outputs=model.outputs,
                 positions=model.positions, acc_offset=model.acc_offset,
                 provenance={**model.provenance, "input_delay": "augmented with u(k-1) "
                                                                "(controllers.timing)"})


def with_output_delay(model):
    """``model`` with its acceleration outputs one step older: z(k+1) = y_acc(k), the
    controller sees z(k).  The positions (what tracking is measured on) are not delayed.

    Parameters
    ----------
    model : controllers.model.Model
        n states, m inputs, p accelerations, D_acc = 0 (a model ``with_input_delay``
        made); the held sample adds p states.

    Returns
    -------
    controllers.model.Model
    """
    if model.D_acc.any():
        raise ValueError("with_output_delay: the model's accelerations depend directly on its "
                         "inputs; delay its input first (with_input_delay).")
    n, p = model.n_states, model.C_acc.shape[0]
    A = np.block([[model.A, np.zeros((n, p))], [model.C_acc, np.zeros((p, p))]])
    B = np.vstack([model.B, np.zeros((p, model.B.shape[1]))])
    C_acc = np.hstack([np.zeros((p, n)), np.eye(p)])
    C_pos = np.hstack([model.C_pos, np.zeros((model.C_pos.shape[0], p))])
    return Model(model.ts, A, B, C_acc, np.zeros_like(model.D_acc), C_pos, inputs=model.inputs,
                 outputs=model.outputs, positions=model.positions,
                 acc_offset=model.acc_offset,
                 provenance={**model.provenance, "output_delay": "the sample held one step "
                                                                 "(controllers.timing)"})


def as_sampled(model, coupling):
    """The plant a controller sees under ``coupling`` (one of ``SAMPLINGS``): ``model``
    itself (Gauss-Seidel), ``with_input_delay(model)`` (Jacobi), or that with its sample
    held one step more (Jacobi with the rotation as a block of its own)."""
    age = SAMPLE_AGE[check(coupling, SAMPLINGS, "coupling")]
    if age == 0:
        return model
    return with_input_delay(model) if age == 1 else with_output_delay(with_input_delay(model))


def design_model(model, timing):
    """The model a design of ``timing`` is computed on."""
    return as_sampled(model, NOMINAL_COUPLING[check(timing, TIMINGS, "timing")])
