"""The co-simulation master: blocks with named ports, the diagram that wires them, the
program of ops one step is, and the simulator that runs it (in C, ``native``, or in
Python)."""
