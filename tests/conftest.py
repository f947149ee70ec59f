"""Shared fixtures: the installed plant FMUs, a plain Co-Simulation runner, and the
trace reader's two chunk scanners.

The runner uses fmpy's list-based calls through cosim.fmi.fmi2.Instance: slow but
obviously right, which is what a test wants.
"""
from pathlib import Path

import pytest

import traces
from cosim.fmi import fmus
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


@pytest.fixture(scope="session")
def two_mass_model_file(tmp_path_factory):
    """A model file as ``cosim identify`` writes it (TwoMass, a short white-noise
    experiment), made once per session; copy it before writing beside it."""
    from cosim.cli import main
    path = tmp_path_factory.mktemp("identified") / "two_mass_model.json"
    assert main(["identify", "TwoMass", "-o", str(path), "--excitation", "white",
                 "--duration", "6"]) == 0
    return path
