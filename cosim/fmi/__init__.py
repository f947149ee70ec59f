"""The FMI boundary: a thin, faithful layer over fmpy (FMPy's own shape).

- ``base``: what FMI 2.0 and 3.0 share: errors with the FMU's log, variables by name,
  the instance and block base classes;
- ``fmi2``, ``fmi3``: an instance and the Co-Simulation block of each version;
- ``units``: the units of the model descriptions;
- ``export``: the FMU builder (a controller file, a signal, the rotation, compiled from C);
- ``fmus``: the plant FMUs built from ``fmu/`` and installed with the package.
"""
