"""Identification (Sec. IV) and LQG controller synthesis (Sec. III, V, VII).

- ``zoh``: exact ZOH c2d / d2c
- ``model``, ``controller_file``, ``matrix_file``: the model and controller files (JSON)
- ``estimator``: the one estimator of an experiment's record, whichever its excitation
- ``n4sid``, ``experiment``, ``identify``, ``output_error``: our N4SID, an experiment's
  record and its preprocessing, the compliance, the validation report, and the
  output-error refinement of a white-noise experiment's model
- ``excitation``, ``periodic``, ``frequency_subspace``, ``frequency_ml``,
  ``identify_periodic``, ``uncertainty``, ``residuals``, ``periodic_plots``: multisines,
  period averaging, the structured frequency-domain ML near the Cramer-Rao bound, its
  uncertainty and the CRB, residual tests, the identification figure
- ``rotation``: the accelerometer rotation (6.14)
- ``weights``, ``h2``, ``lqg``, ``mixed_sensitivity``: the paper's weights, the standard
  problem and its Riccati solve, and the design
- ``analysis``, ``robustness``, ``sensor_noise``: the closed loop (5.2)-(5.5), its
  margins, and the design from the measured accelerometer noise

Mathematics on arrays and files only: no FMI and no master (``cosim`` runs the
experiments, linearizes the FMUs, builds the FMUs, ``cosim.fmi.export``, and holds the
command lines); the layering is checked by tests/test_architecture.py.
"""
