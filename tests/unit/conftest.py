"""The unit tier runs no FMU: mathematics on arrays, file formats, the code's layering.
An FMU loaded here fails the test, so the tier stays what its name says."""
import fmpy
import fmpy.fmi2
import fmpy.fmi3
import pytest

#: fmpy's entry points to an FMU: its model description, its archive, its instances
ENTRY_POINTS = [(fmpy, "read_model_description"), (fmpy, "extract"),
                (fmpy.fmi2, "FMU2Slave"), (fmpy.fmi2, "FMU2Model"),
                (fmpy.fmi3, "FMU3Slave"), (fmpy.fmi3, "FMU3Model")]


def _refuse(*args, **kwargs):
    raise AssertionError("a unit test loaded an FMU: it belongs in tests/fmu or "
                         "tests/integration")


@pytest.fixture(autouse=True)
def no_fmu(monkeypatch):
    for module, name in ENTRY_POINTS:
        monkeypatch.setattr(module, name, _refuse)
