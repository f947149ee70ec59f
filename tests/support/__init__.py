"""What several test modules share, apart from fixtures (those live in conftest.py):
independent truths and rigs the tests compare the project against.

- ``models``: the two-mass model from the paper's printed equations, an exact ZOH,
  and a plain fmpy Co-Simulation runner of an FMU;
- ``loops``: a small closed loop of the master, and its numpy twin;
- ``rig``: a rig's ROS 2 recording (JointState, Imu) of an experiment;
- ``external_masters``: libcosim and ecos, with plain connections;
- ``vendor_arm``: the vendor-like plant FMU (data/vendor_fmu) and its own linear model;
- ``faults3``: the FMI 3.0 FMU that injects faults (data/fmi3);
- ``texts``: a String output that changes at every step (the Reference-FMU Feedthrough).

``DATA`` is the folder of the tests' files (C sources, schemas, system files).
"""
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data"
