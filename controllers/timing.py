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
"""
import numpy as np

from controllers.model import Model

#: [s] The paper's sample time (Sec. VIII): its weights' and controllers', and the
#: master's step where no system or study file gives one.
TS_PAPER = 1e-4
TIMINGS = ("delayed", "paper")
COUPLINGS = ("gauss-seidel", "jacobi")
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


def as_sampled(model, coupling):
    """The plant a controller sees under ``coupling``: ``model`` itself (Gauss-Seidel) or
    ``with_input_delay(model)`` (Jacobi)."""
    check(coupling, COUPLINGS, "coupling")
    return model if coupling == "gauss-seidel" else with_input_delay(model)


def design_model(model, timing):
    """The model a design of ``timing`` is computed on."""
    return as_sampled(model, NOMINAL_COUPLING[check(timing, TIMINGS, "timing")])
