"""Discrete LQG position control from acceleration feedback, Sec. III, V and VII: the
design of a checked controller file from a model.

``design`` builds the standard problem (``controllers.h2``, plain (3.2)-(3.5)) or the
mixed-sensitivity one (``controllers.mixed_sensitivity``, (7.4)-(7.7)) on the model
of the chosen sample timing (``controllers.timing``), solves it with its residual and
pole checks (``controllers.h2.solve``), and attaches the robustness report under both
couplings (``controllers.robustness``).
"""
import numpy as np

from controllers import mixed_sensitivity, robustness, robustness_report
from controllers import weights
from controllers.controller_file import Controller
from controllers.h2 import (STABILITY_MARGIN, check_margin, checked_matrix, optimal_cost, solve,
                            standard_problem)
from controllers.timing import DEFAULT_TIMING, TIMINGS, check, design_model


def design(model, mixed=False, timing=DEFAULT_TIMING, R=weights.R_GAIN, D1=None, D2=weights.D2_GAIN,
           eps=weights.EPS, W_r=None, W_s=None, W_cs=None, position_unit="m", model_file=None,
           margin=STABILITY_MARGIN):
    """A checked LQG controller for ``model``: plain (3.2)-(3.5), or ``mixed`` (7.4)-(7.7).

    ``timing`` is the sample timing designed for (``controllers.timing``):
    ``"delayed"`` designs on ``with_input_delay(model)`` (the sample holds
    u(k-1), as in Jacobi masters and on hardware), ``"paper"`` on (2.8) as
    printed.  D1 defaults to the B of that design model: noise enters with the
    inputs, and for ``"delayed"`` the remembered input carries it too.  A number
    D1 means that times this B; a D1 matrix for ``model`` (n rows) is extended
    by zero rows there.
    ``position_unit`` ("m" or "mm") is the unit positions and commands are
    weighted in; the controller file always takes r in m.  W_s and W_cs default
    to the paper's (weights.w_s, weights.w_cs).  The model's ``acc_offset``
    becomes the controller's ``input_offset`` on the accelerations (zero, and
    said so in the provenance, when the model has none).  The robustness report
    against ``model``, under both couplings, goes into the provenance; the
    closed loop under the timing's own coupling must be stable by ``margin``.

    Returns
    -------
    controllers.controller_file.Controller
        Inputs y_acc1, y_acc2 [m/s^2], r1, r2 [m]; outputs u1, u2; D = 0.
    """
    check(timing, TIMINGS, "timing")
    if position_unit not in weights.POSITION_UNITS:
        raise ValueError(f"position_unit {position_unit!r}; choose one of "
                         f"{', '.join(weights.POSITION_UNITS)}.")
    scale = weights.POSITION_UNITS[position_unit]
    _check_meaningful(model)
    plant = design_model(model, timing)
    if np.isscalar(D1):  # that times the design model's B
        D1 = float(D1) * plant.B
    elif D1 is not None and timing == "delayed":  # the remembered input gets no noise of its own
        D1 = checked_matrix("D1", D1, (model.n_states, None))
        D1 = np.vstack([D1, np.zeros((model.B.shape[1], D1.shape[1]))])
    scaled = _scaled_positions(plant, scale)
    if mixed:
        problem = mixed_sensitivity.augmented_problem(scaled, R=R, D1=D1, D2=D2, eps=eps, W_r=W_r,
                                                      W_s=W_s, W_cs=W_cs)
    else:
        problem = standard_problem(scaled, R=R, D1=D1, D2=D2, eps=eps, W_r=W_r)
    sol = solve(problem, margin=margin)
    p, q = model.C_acc.shape[0], model.C_pos.shape[0]
    B_c = sol.B_c.copy()
    B_c[:, p:] *= scale  # the controller takes r in m; the design saw it in position_unit
    acc_offset = np.zeros(p) if model.acc_offset is None else np.asarray(model.acc_offset)
    controller = Controller(model.ts, sol.A_c, B_c, sol.C_c, np.zeros((sol.C_c.shape[0], B_c.shape[1])),
                            inputs=[f"y_acc{i + 1}" for i in range(p)]
                            + [f"r{i + 1}" for i in range(q)],
                            outputs=[f"u{i + 1}" for i in range(model.B.shape[1])],
                            timing=timing, input_offset=np.concatenate([acc_offset, np.zeros(q)]))
    report = robustness.report(model, controller)
    # in exact arithmetic the loop's poles are the regulator's and predictor's, checked above;
    # this checks the loop as it will run, with A_c rounded and the L D K cancellation
    nominal = report.nominal_coupling
    check_margin(report.couplings[nominal].closed_loop_1_minus_radius, margin,
                  f"closed loop (5.2) on the model under {nominal} coupling",
                  "rounding in A_c + B_c12 D_acc C_c; increase R or eps")
    controller.provenance = {
        "model_file": model_file, "model_provenance": model.provenance,
        "design": {**problem.settings, "position_unit": position_unit, "timing": timing},
        "acc_offset": {"m_s2": acc_offset.tolist(),
                       "source": "the model's acc_offset" if model.acc_offset is not None
                       else "the model has no acc_offset: assumed 0"},
        "riccati": sol.checks, "optimal_h2_cost": optimal_cost(problem, sol),
        robustness_report.PROVENANCE_KEY: report.summary(),
    }
    return controller


#: Relative size (of the largest Markov parameter, to |C| |B| + |D|) below which an
#: input-to-output map is taken as zero.
DEGENERATE_TOLERANCE = 1e-10


def _check_meaningful(model):
    """Refuse a model an LQG design cannot act on, naming the cause: inputs that reach
    neither the accelerations nor the positions.  (Modes the inputs cannot move or the
    measurements cannot see, on or outside the unit circle, are refused by ``solve``'s
    stabilizability and detectability checks of the design problem.)"""
    for name, C, D in (("accelerations", model.C_acc, model.D_acc),
                       ("positions", model.C_pos, None)):
        if not _depends_on_inputs(model.A, model.B, C, D):
            raise ValueError(f"model: its {name} do not depend on its inputs (every Markov "
                             f"parameter {'D, ' if D is not None else ''}C A^k B is zero); a "
                             f"controller could not act on them. Check B, C_"
                             f"{'acc and D_acc' if D is not None else 'pos'}.")


def _depends_on_inputs(A, B, C, D):
    """Whether y = C x (+ D u) depends on u at all: a Markov parameter D, C A^k B (k < n)
    is non-zero relative to |C| |B| + |D|."""
    markov = ([] if D is None else [D]) + [C @ np.linalg.matrix_power(A, k) @ B
                                           for k in range(len(A))]
    largest = max(np.abs(m).max(initial=0.0) for m in markov)
    scale = np.linalg.norm(C) * np.linalg.norm(B) + (0.0 if D is None else np.linalg.norm(D))
    return largest > DEGENERATE_TOLERANCE * scale and largest > 0


def _scaled_positions(model, scale):
    if scale == 1.0:
        return model
    from controllers.model import Model
    return Model(model.ts, model.A, model.B, model.C_acc, model.D_acc, scale * model.C_pos,
                 inputs=model.inputs, outputs=model.outputs, positions=model.positions,
                 acc_offset=model.acc_offset, provenance=model.provenance)
