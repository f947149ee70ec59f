"""Shared fixtures: the installed plant FMUs, a plain Co-Simulation runner, and the
trace reader's two chunk scanners.

The runner uses fmpy's list-based calls through cosim.fmi.fmi2.Instance: slow but
obviously right, which is what a test wants.
"""
from pathlib import Path

import numpy as np
import pytest

import traces
from cosim.fmi import fmus
from cosim.fmi.fmi2 import Instance
from cosim.fmi.base import read_fmu
from traces import _scan as scan


@pytest.fixture(params=["C", "numpy"])
def implementation(request, monkeypatch):
    """The test runs with traces._scan's C library and again with its numpy code; C is
    skipped only from a source tree, where the library is not built."""
    if request.param == "numpy":
        monkeypatch.setattr(scan, "NATIVE", None)
    elif scan.NATIVE is None:
        if (Path(traces.__file__).resolve().parent.parent / "pyproject.toml").is_file():
            pytest.skip(f"traces is imported from the source tree, which has no scan library "
                        f"(`pip install .` builds it; or set {scan.LIBRARY_ENV})")
        pytest.fail("the installed traces package has no traces_native library")
    return request.param


@pytest.fixture(scope="session")
def linkage():
    return fmus.path("TwoBarLinkage")


@pytest.fixture(scope="session")
def two_mass():
    return fmus.path("TwoMass")


def start_values(path):
    """The parameters' start values from the model description: {name: float}."""
    return {v.name: float(v.start) for v in read_fmu(path).modelVariables
            if v.causality == "parameter" and v.type == "Real"}


def run_cs(path, h, n_steps, outputs, parameters=None, inputs=None):
    """Step an FMU n_steps times at h [s] and record outputs at every point.

    Parameters
    ----------
    inputs : callable, optional
        ``inputs(k) -> dict`` of input values held over step k.

    Returns
    -------
    ndarray, shape (n_steps + 1, len(outputs)); row k is at t = k h.
    """
    with Instance(path) as inst:
        inst.initialize(parameters)
        out_vr = [inst.vr(n) for n in outputs]
        rows = np.empty((n_steps + 1, len(outputs)))
        for k in range(n_steps):
            if inputs is not None:
                inst.set(inputs(k))
            rows[k] = inst.fmu.getReal(out_vr)
            with inst.errors(f"step {k}"):
                inst.fmu.doStep(k * h, h)
        rows[n_steps] = inst.fmu.getReal(out_vr)
    return rows
