"""linkage-cosim: FMU plants, a co-simulation master and the paper's pipeline.

- ``cosim.fmus``: the plant FMUs built from ``fmu/`` (``cosim.fmus.path("TwoBarLinkage")``)
- ``cosim.fmi``: a thin layer over fmpy with clear errors (``Instance``, ``FmuError``)
- ``cosim.linearize``: the true linearization of an FMU through Model Exchange, and
  ``true_model``, a bundled plant's exact discrete acceleration/position model
- ``cosim.experiment``, ``cosim.identification``: identification experiments through
  the master, and the chain experiment -> N4SID -> validation
- ``cosim.blocks``, ``cosim.diagram``, ``cosim.simulator``: the block-diagram master
  (``cosim.native``: its loop in C; ``cosim.fmu3``: FMI 3.0 blocks)
- ``cosim.system``: system files (TOML); ``cosim.paper``: the paper reproduction
- ``cosim.cli`` and ``cosim.*_cli``: the command line
"""
from . import fmus
from .fmi import FmuError, Instance
from .linearize import Linearization, linearize

__all__ = ["fmus", "FmuError", "Instance", "Linearization", "linearize"]
