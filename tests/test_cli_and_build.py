"""The `cosim` command and the plain CMake build that C users run."""
import json
import shutil
import subprocess
from pathlib import Path

import fmpy
import pytest
from fmpy.validation import validate_fmu

from cosim import fmus
from cosim.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_fmu_list_names_both_plants(capsys):
    assert main(["fmu", "list"]) == 0
    out = capsys.readouterr().out
    assert "TwoBarLinkage" in out and "TwoMass" in out


def test_fmu_info_shows_units_and_starts(capsys):
    assert main(["fmu", "info", "TwoBarLinkage"]) == 0
    out = capsys.readouterr().out
    assert "Kp1" in out and "[N.m/rad]" in out and "480" in out
    assert "States (Model Exchange): theta1, theta2, omega1, omega2, eta1, eta2" in out


@pytest.mark.parametrize("model", ["TwoBarLinkage", "TwoMass"])
def test_fmu_validate_passes(model, capsys):
    assert main(["fmu", "validate", model]) == 0
    assert "valid" in capsys.readouterr().out


def test_unknown_fmu_is_a_clear_error(capsys):
    assert main(["fmu", "info", "NoSuchModel"]) == 2
    err = capsys.readouterr().err
    assert "No FMU named 'NoSuchModel'" in err and "TwoBarLinkage" in err


def test_paper_json_reports_the_plants(capsys):
    assert main(["paper", "--json"]) == 0
    out = capsys.readouterr().out
    results = json.loads(out[out.index("{"):])
    assert results["linkage"]["J0_matches_paper_to_3_digits"] is True
    assert results["linkage"]["stable"] is True
    assert results["not_yet_in_this_release"]  # honest about what is missing


@pytest.mark.slow
def test_plain_cmake_build_makes_valid_fmus(tmp_path):
    cmake = shutil.which("cmake")
    assert cmake, "cmake is needed for the plain C build"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cmake, "-S", str(ROOT / "fmu"), "-B", str(tmp_path),
                    f"-DFMI2_INCLUDE_DIR={headers}"], check=True, capture_output=True)
    subprocess.run([cmake, "--build", str(tmp_path)], check=True, capture_output=True)
    for model in ("TwoBarLinkage", "TwoMass"):
        built = tmp_path / "fmus" / f"{model}.fmu"
        assert validate_fmu(str(built)) == []
        # same sources, same variable table: the same GUID as the installed FMU
        assert fmpy.read_model_description(str(built)).guid == \
            fmpy.read_model_description(str(fmus.path(model))).guid


def test_cmake_without_headers_explains_what_to_do(tmp_path):
    cmake = shutil.which("cmake")
    if cmake is None:
        pytest.skip("cmake not installed")
    result = subprocess.run([cmake, "-S", str(ROOT / "fmu"), "-B", str(tmp_path),
                             f"-DFMI2_INCLUDE_DIR={tmp_path}"], capture_output=True, text=True)
    assert result.returncode != 0
    assert "FMI 2.0 headers not found" in result.stderr and "FMI2_INCLUDE_DIR" in result.stderr
