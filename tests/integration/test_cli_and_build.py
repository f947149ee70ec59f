"""The `cosim` command and the plain CMake build that C users run."""
import shutil
import subprocess
from pathlib import Path

import pytest

from cosim.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_fmu_list_names_both_plants_in_both_fmi_versions(capsys):
    assert main(["fmu", "list"]) == 0
    out = capsys.readouterr().out
    for name, version in (("TwoBarLinkage", "2.0"), ("TwoMass", "2.0"), ("TwoBarLinkage3", "3.0"),
                          ("TwoMass3", "3.0")):
        assert f"  {name:15s} FMI {version}  " in out, name


def test_fmu_info_of_an_fmi3_build(capsys):
    assert main(["fmu", "info", "TwoMass3"]) == 0
    out = capsys.readouterr().out
    assert "TwoMass3  (FMI 3.0, CoSimulation)" in out and "[N/m]" in out
    assert "States (Model Exchange)" not in out


def test_fmu_info_shows_units_and_starts(capsys):
    assert main(["fmu", "info", "TwoBarLinkage"]) == 0
    out = capsys.readouterr().out
    assert "Kp1" in out and "[N.m/rad]" in out and "480" in out
    assert "States (Model Exchange): theta1, theta2, omega1, omega2, eta1, eta2" in out


@pytest.mark.parametrize("model", ["TwoBarLinkage", "TwoMass", "TwoBarLinkage3", "TwoMass3"])
def test_fmu_validate_passes(model, capsys):
    assert main(["fmu", "validate", model]) == 0
    assert "valid" in capsys.readouterr().out


def test_unknown_fmu_is_a_clear_error(capsys):
    assert main(["fmu", "info", "NoSuchModel"]) == 2
    err = capsys.readouterr().err
    assert "No FMU named 'NoSuchModel'" in err and "TwoBarLinkage" in err


def test_cmake_without_headers_explains_what_to_do(tmp_path):
    cmake = shutil.which("cmake")
    if cmake is None:
        pytest.skip("cmake not installed")
    result = subprocess.run([cmake, "-S", str(ROOT / "fmu"), "-B", str(tmp_path),
                             f"-DFMI2_INCLUDE_DIR={tmp_path}"], capture_output=True, text=True)
    assert result.returncode != 0
    assert "FMI 2.0 headers not found" in result.stderr and "FMI2_INCLUDE_DIR" in result.stderr
