"""linkage-cosim: FMU plants, a co-simulation master and the paper's pipeline.

Subpackages, each importing only those after it (docs/architecture.md):

- ``cosim.cli``: the ``cosim`` command line (argparse and printing; nothing imports it)
- ``cosim.workflows``: what the commands do (identification, design, the paper, campaigns,
  the FMUs' linearization and true models)
- ``cosim.files``: system, study and SSP files, and the bundled examples
- ``cosim.fmi``: the FMI boundary over fmpy, the FMU builder, the plant FMUs
  (``cosim.fmi.fmus.path("TwoBarLinkage")``)
- ``cosim.master``: blocks, the diagram, the simulator and its C loop

``fmus``, ``FmuError``, ``Instance``, ``Linearization`` and ``linearize`` are re-exported.
"""
from .fmi import fmus
from .fmi.base import FmuError
from .fmi.fmi2 import Instance
from .workflows.linearize import Linearization, linearize

__all__ = ["fmus", "FmuError", "Instance", "Linearization", "linearize"]
