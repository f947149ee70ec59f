"""Identification (Sec. IV) and LQG controller synthesis (Sec. III, V, VII).

- ``zoh``: exact ZOH c2d / d2c
- ``model``, ``controller_file``, ``matrix_file``: the model and controller files (JSON)
- ``n4sid``, ``experiment``, ``identify``: our N4SID, an experiment's record and its
  preprocessing, the compliance and the validation report
- ``rotation``: the accelerometer rotation (6.14)
- ``weights``, ``h2``, ``lqg``, ``mixed_sensitivity``: the paper's weights, the standard
  problem and its Riccati solve, and the design
- ``analysis``, ``robustness``: the closed loop (5.2)-(5.5) and its margins
- ``export``: the controller as an FMI 2.0 Co-Simulation FMU

Mathematics on arrays and files only: no FMI and no master (``cosim`` runs the
experiments, linearizes the FMUs and holds the command lines); the layering is
checked by tests/test_architecture.py.
"""
