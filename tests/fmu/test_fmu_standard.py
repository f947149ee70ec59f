"""Both FMUs are standard: fmpy's validator, fmutool -check, and a second FMI
master (ecospy, C++) all accept them and agree with fmpy.  Their FMI 3.0 builds
(TwoBarLinkage3, TwoMass3) pass the validator and fmutool too."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from support.models import run_cs
from support.external_masters import load_ecospy

MODELS = ["TwoBarLinkage", "TwoMass"]
ALL_BUILDS = MODELS + [m + "3" for m in MODELS]


@pytest.mark.parametrize("model", ALL_BUILDS)
def test_fmpy_validation_is_clean(model):
    from cosim.fmi import fmus
    assert validate_fmu(str(fmus.path(model))) == []


@pytest.mark.parametrize("model", ALL_BUILDS)
def test_fmutool_check_passes(model):
    from cosim.fmi import fmus
    fmutool = Path(sys.executable).with_name("fmutool")
    exe = str(fmutool) if fmutool.exists() else shutil.which("fmutool")
    assert exe, "fmutool (pip install fmu-manipulation-toolbox) is required"
    result = subprocess.run([exe, "-input", str(fmus.path(model)), "-check"],
                            capture_output=True, text=True, timeout=300)
    report = result.stdout + result.stderr
    assert result.returncode == 0, report
    assert "No semantic error" in report, report


def test_ecospy_runs_linkage_like_fmpy(linkage):
    """ecos (C++ master) and fmpy run TwoBarLinkage 1 s at 1e-4 with constant torques."""
    ecospy = load_ecospy()
    names = ["X", "Y", "acc_n", "acc_t"]
    torques = {"u1": 0.1, "u2": -0.05}
    structure = ecospy.EcosSimulationStructure()
    structure.add_model("plant", str(linkage))
    structure.add_parameter_set("torques", {f"plant::{k}": v for k, v in torques.items()})
    with ecospy.EcosSimulation(structure=structure, step_size=1e-4) as sim:
        sim.init(parameter_set="torques")
        sim.step(10000)
        ecos = np.array([sim.get_real(f"plant::{n}") for n in names])
        sim.terminate()
    ours = run_cs(linkage, 1e-4, 10000, names, parameters=torques)[-1]
    assert np.max(np.abs(ours - ecos)) <= 1e-12, (ours, ecos)
    at_rest = run_cs(linkage, 1e-4, 0, names)[0]
    assert np.max(np.abs(ours[:2] - at_rest[:2])) > 1e-6  # the torques moved the tip


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_fmu_rebuilds_from_its_own_sources(model, tmp_path):
    """The FMU's sources/ rebuild a binary that runs the same trajectory."""
    import zipfile
    import fmpy
    from cosim.fmi import fmus
    src = fmus.path(model)
    unzipped = tmp_path / "fmu"
    with zipfile.ZipFile(src) as z:
        z.extractall(unzipped)
    headers = Path(fmpy.__file__).parent / "c-code"
    library = next((unzipped / "binaries").glob("*/*"))
    library.unlink()
    sources = [str(p) for p in (unzipped / "sources").glob("*.c")]
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", "-I", str(headers), "-I",
                    str(unzipped / "sources"), *sources, "-o", str(library), "-lm"], check=True)
    rebuilt = tmp_path / f"{model}.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", unzipped)
    rebuilt.with_suffix(".zip").rename(rebuilt)
    out = [v.name for v in fmpy.read_model_description(str(src)).modelVariables
           if v.causality == "output"]
    inputs = lambda k: {"u1": 0.1 * np.sin(k / 50), "u2": 0.05}
    a = run_cs(src, 1e-3, 200, out, inputs=inputs)
    b = run_cs(rebuilt, 1e-3, 200, out, inputs=inputs)
    assert np.allclose(a, b, rtol=1e-13, atol=1e-15)
