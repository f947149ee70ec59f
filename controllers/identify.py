"""Acceleration-based identification (Sec. IV) of a white-noise record: N4SID -> model.

Two paths, chosen by the hold N_h of the excitation:

- ``hold = 1``, the paper's: plain white torque, N4SID on the raw data at ts.
  At ts = 1e-4 s, A is close to I, the order-revealing singular values are
  1e-3 (two-mass) to 1e-6 (linkage) of the first, and 1e-3 relative sensor
  noise or the linkage's nonlinear distortion buries them.
- ``hold > 1``, multi-rate: each input value is held N_h steps, N4SID runs on
  the samples k = 0, N_h, 2 N_h, ... at ts_h = N_h ts (where the ZOH model is
  exact), and A, B are mapped exactly to ts by A_c, B_c = d2c(A_h, B_h, ts_h),
  A, B = c2d(A_c, B_c, ts); C_acc and D_acc are the same at both rates.  With
  ``decimation="average"`` (the default) the outputs are instead averaged over
  each hold interval, an exact linear map as well
  (``controllers.rates.interval_average``), with sqrt(N_h) times less white noise;
  C_acc and D_acc are mapped back exactly.
  Conditions: the hold is exact (the input really is constant over each
  interval), and no mode lies near the hold rate's Nyquist frequency
  1/(2 ts_h) (the matrix logarithm is then the unique real one).

The compliance output matrix C_pos then follows from (4.3)-(4.11)
(``controllers.compliance.compliance_printed``) or exactly from C_acc A_c^-2
(``compliance_exact``).  The model's checks are ``controllers.validation`` (against a
true model) and ``controllers.holdout`` (on held-back data); its figures are in
``controllers.identification_plots``.
"""
import time

import numpy as np

from controllers import experiment as exp
from controllers.compliance import (COMPLIANCE_METHODS, compliance_exact, compliance_printed,
                                    zero_dc_inertance)
from controllers.model import Model
from controllers.n4sid import n4sid
from controllers.progress import quarters
from controllers.rates import output_map_from_average, to_fast_rate


def estimate_n4sid(record, noise=0.0, order=None, horizon=40, weighting="N4SID",
                        compliance="exact", enforce_stability=True, decimation="average",
                        say=None, ts=None):
    """The inertance and compliance of a white-noise experiment's record, by N4SID (the
    estimator ``controllers.estimator.estimate`` calls for such a record).

    Parameters
    ----------
    record : controllers.experiment.Experiment
    noise : float
        White sensor noise added to y_acc, relative to each channel's std.
    order : int, optional
        Model order; default: the suggestion from the singular values.
    horizon : int
        N4SID block rows.
    weighting : {"N4SID", "MOESP", "CVA"}
    compliance : {"exact", "printed"}
    enforce_stability : bool
    decimation : {"average", "sample"}
        With hold > 1: identify on the means of y_acc over the hold intervals
        (sqrt(hold) times less white noise; C and D are then mapped back
        exactly by ``rates.output_map_from_average``), or on every hold-th sample.
    say : callable(str), optional
        Receives a line at each quarter of the QR and one with N4SID's result.
    ts : float, optional
        The model's sample time [s]; default the record's.  Another one (a recording
        at 1 kHz, a controller at 10 kHz) maps (A, B) exactly through the ZOH
        inverse (``rates.to_fast_rate``).

    Returns
    -------
    (Model, N4sidResult)
        The model at ``ts``, with its provenance.
    """
    if compliance not in COMPLIANCE_METHODS:
        raise ValueError(f"identify: unknown compliance method {compliance!r}; choose one of "
                         f"{', '.join(COMPLIANCE_METHODS)}.")
    if decimation not in ("sample", "average"):
        raise ValueError(f"identify: decimation must be 'sample' or 'average', not {decimation!r}.")
    say = say or (lambda text: None)
    start, hold, model_ts = time.perf_counter(), record.hold, ts or record.ts
    ts = record.ts
    u, y, ts_id = exp.preprocess(record, noise=noise, decimation=decimation)
    qr_progress = quarters(say, lambda done, total: f"  QR of the block Hankel matrix: "
                                                    f"{done}/{total} columns")
    result = n4sid(u, y, order=order, horizon=horizon, weighting=weighting,
                   enforce_stability=enforce_stability, progress=qr_progress)
    A, B = (result.A, result.B) if hold == 1 else to_fast_rate(result.A, result.B, ts_id, ts)
    C_acc, D_acc = result.C, result.D
    if decimation == "average" and hold > 1:
        C_acc, D_acc = output_map_from_average(A, B, C_acc, D_acc, hold)
    if model_ts != ts:
        A, B, ts = *to_fast_rate(A, B, ts, model_ts), model_ts
    D_acc_fit, D_acc = D_acc, zero_dc_inertance(A, B, C_acc)
    if compliance == "printed":
        C_pos, _ = compliance_printed(A, B, C_acc, D_acc, ts)
    else:
        C_pos = compliance_exact(A, B, C_acc, ts)
    elapsed = time.perf_counter() - start
    say(f"  N4SID on {u.shape[0]} samples at {ts_id:g} s in {elapsed:.1f} s: order "
        f"{result.order} ({result.order_reason})")
    provenance = {
        "source": "acceleration-based identification (controllers.identify)",
        "experiment": record.settings,
        "path": "paper (raw white noise)" if hold == 1 else "multi-rate (held white noise)",
        "identification_ts_s": ts_id,
        "options": {"order": order, "horizon": horizon, "weighting": weighting,
                    "enforce_stability": enforce_stability, "noise_relative": noise,
                    "decimation": decimation if hold > 1 else "none",
                    "compliance": compliance},
        "n_samples": int(u.shape[0]),
        "singular_values": result.singular_values,
        "order": result.order, "suggested_order": result.suggested_order,
        "order_reason": result.order_reason,
        "stability_enforced": result.stability_enforced,
        "zero_dc_inertance": {"D_acc": "-C_acc (I - A)^-1 B (compliance.zero_dc_inertance)",
                              "relative_change_of_fitted_D_acc": float(
                                  np.linalg.norm(D_acc - D_acc_fit) / np.linalg.norm(D_acc_fit))},
        "fit": {"relative_residual": result.relative_residual,
                "noise_covariance_R": result.R},
        "runtime_s": {"identification": elapsed},
        "trace": record.settings["trace"],
    }
    model = Model(ts, A, B, C_acc, D_acc, C_pos, inputs=record.settings["inputs"],
                  outputs=record.acceleration_names(), positions=record.position_names(),
                  acc_offset=exp.rest_reading(record).tolist(), provenance=provenance)
    return model, result
