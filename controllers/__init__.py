"""Identification (Sec. IV) and LQG controller synthesis (Sec. III, V, VII).

- ``zoh``: exact ZOH c2d / d2c
- ``model``, ``controller_file``, ``matrix_file``: the model and controller files (JSON)
- ``estimator``: the one estimator of an experiment's record, whichever its excitation
- ``n4sid``, ``experiment``, ``identify``, ``output_error``: our N4SID, an experiment's
  record and its preprocessing, the N4SID estimator of a white-noise record, and the
  output-error refinement of its model
- ``compliance``, ``rates``: the compliance (4.3)-(4.11) and the zero-DC inertance, and
  the exact maps between sample rates and from hold-interval means
- ``validation``, ``holdout``: a model against the true model of its plant, and its fit
  on held-back data
- ``excitation``, ``periodic``, ``frequency_subspace``, ``frequency_ml``,
  ``identify_periodic``, ``uncertainty``, ``residuals``: multisines, period averaging,
  the structured frequency-domain ML near the Cramer-Rao bound, its uncertainty and the
  CRB, residual tests
- ``identification_plots``: the identification figures (singular values, Bode against
  the truth, the periodic fit)
- ``rotation``: the accelerometer rotation (6.14)
- ``weights``, ``h2``, ``lqg``, ``mixed_sensitivity``: the paper's weights, the standard
  problem and its Riccati solve, and the design
- ``analysis``, ``robustness``, ``sensor_noise``: the closed loop (5.2)-(5.5), its
  margins, and the design from the measured accelerometer noise

Mathematics on arrays and files only: no FMI and no master (``cosim`` runs the
experiments, linearizes the FMUs, builds the FMUs, ``cosim.fmi.export``, and holds the
command lines); the layering is checked by tests/test_architecture.py.
"""
