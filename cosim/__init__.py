"""linkage-cosim: FMU plants, a co-simulation master and the paper's pipeline.

Subpackages, each importing only those after it (docs/architecture.md):

- ``cosim.cli``: the ``cosim`` command line (argparse and printing; nothing imports it)
- ``cosim.workflows``: what the commands do (identification, design, the paper, campaigns,
  the FMUs' linearization and true models)
- ``cosim.files``: system, study and SSP files, and the bundled examples
- ``cosim.fmi``: the FMI boundary over fmpy, the FMU builder, the plant FMUs
  (``cosim.fmi.fmus.path("TwoBarLinkage")``)
- ``cosim.master``: blocks, the diagram, the simulator and its C loop

``fmus``, ``FmuError``, ``Instance``, ``Linearization`` and ``linearize`` are re-exported,
imported when first used, so that a command that needs no FMU (``cosim design`` on a model
file) does not load fmpy.
"""
import importlib

_HOMES = {"fmus": ".fmi.fmus", "FmuError": ".fmi.errors", "Instance": ".fmi.fmi2",
          "Linearization": ".workflows.linearize", "linearize": ".workflows.linearize"}
__all__ = list(_HOMES)


def __getattr__(name):
    if name == "fmus":
        return importlib.import_module(_HOMES[name], __name__)
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name], __name__), name)
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")
