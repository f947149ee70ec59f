"""The FMI contract: bad parameters and steps give fmi2Error with a message that
names the culprit, wrong call orders return errors without crashing, any step
size lands exactly, and direct feedthrough is visible before a step.  The glue's
state table and parameter ranges are checked for the FMI 3.0 builds too."""
import ctypes
import sys

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from support.models import run_cs
from cosim.fmi import fmus
from cosim import linearize
from cosim.fmi.base import FmuError
from cosim.fmi.fmi2 import Instance
from cosim.fmi.fmi3 import Instance3


@pytest.mark.parametrize("name,value", [("m1", -1.0), ("m2", 0.0), ("a2", 0.0), ("a1", -0.5)])
def test_bad_linkage_parameter_names_it(linkage, name, value):
    with Instance(linkage) as inst, pytest.raises(FmuError, match=f"'{name}'"):
        inst.initialize({name: value})


@pytest.mark.parametrize("name", ["m1", "m2"])
def test_bad_two_mass_parameter_names_it(two_mass, name):
    with Instance(two_mass) as inst, pytest.raises(FmuError, match=f"'{name}'.*> 0"):
        inst.initialize({name: 0.0})


def test_nan_parameter_is_refused(linkage):
    with Instance(linkage) as inst, pytest.raises(FmuError, match="'Kp1' is not a finite"):
        inst.initialize({"Kp1": float("nan")})


@pytest.mark.parametrize("h", [0.0, -1e-4])
def test_nonpositive_step_is_an_error(linkage, h):
    with Instance(linkage) as inst:
        inst.initialize()
        with pytest.raises(FmuError, match="communicationStepSize must be > 0"):
            with inst.errors("fmi2DoStep"):
                inst.fmu.doStep(0.0, h)


def test_unknown_variable_lists_close_names(linkage):
    with Instance(linkage) as inst, pytest.raises(FmuError, match="Did you mean.*theta1_eq"):
        inst.set({"theta1eq": 0.0})


def raw(inst, name, *args):
    """Call an FMI function straight from the library, bypassing fmpy's checks."""
    return getattr(inst.fmu.dll, name)(*args)


def test_wrong_call_order_returns_errors(linkage):
    with Instance(linkage) as inst:
        c = ctypes.c_void_p(inst.fmu.component)  # a full-width pointer for unprototyped calls
        vr = (ctypes.c_uint * 1)(inst.vr("X"))
        value = (ctypes.c_double * 1)(1.0)
        dt = ctypes.c_double
        assert raw(inst, "fmi2DoStep", c, dt(0.0), dt(1e-3), 1) == 3          # before init
        assert raw(inst, "fmi2ExitInitializationMode", c) == 3                # not entered
        assert raw(inst, "fmi2SetReal", c, vr, ctypes.c_size_t(1), value) == 3  # an output
        assert raw(inst, "fmi2GetDerivatives", c, value, ctypes.c_size_t(1)) == 3  # ME only
        assert raw(inst, "fmi2DoStep", None, dt(0.0), dt(1e-3), 1) == 3       # NULL instance
        assert "must not be called in state Instantiated" in inst.log.text()
        assert "'X' is an output" in inst.log.text()
        inst.initialize()
        assert raw(inst, "fmi2EnterInitializationMode", c) == 3               # twice
        param = (ctypes.c_uint * 1)(inst.vr("m1"))
        assert raw(inst, "fmi2SetReal", c, param, ctypes.c_size_t(1), value) == 3
        assert "fixed" in inst.log.text()
        inst.fmu.doStep(0.0, 1e-3)  # the errors above left the instance usable


def refusals(inst, call, *args):
    """The status of a raw call and the messages it logged."""
    before = len(inst.log.messages)
    status = raw(inst, call, ctypes.c_void_p(inst.fmu.component), *args)
    return status, inst.log.messages[before:]


DT = ctypes.c_double


@pytest.mark.parametrize("call, args, initialized, message", [
    ("fmi2DoStep", (DT(0.0), DT(1e-3), 1), False,
     "fmi2DoStep must not be called in state Instantiated."),
    ("fmi2ExitInitializationMode", (), False,
     "fmi2ExitInitializationMode must not be called in state Instantiated."),
    ("fmi2SetupExperiment", (0, DT(0.0), DT(0.0), 0, DT(1.0)), True,
     "fmi2SetupExperiment must not be called in state StepComplete."),
    ("fmi2EnterEventMode", (), True,
     "fmi2EnterEventMode is a Model Exchange function; this instance is Co-Simulation."),
])
def test_a_call_in_a_wrong_state_is_refused_with_its_name(two_mass, call, args, initialized,
                                                          message):
    with Instance(two_mass) as inst:
        if initialized:
            inst.initialize()
        status, logged = refusals(inst, call, *args)
        assert (status, logged) == (3, [f"[Error] {message}"])  # fmi2Error, one message
        if not initialized:
            inst.initialize()  # a refused call changed nothing: the instance goes on
        inst.fmu.doStep(0.0, 1e-3)


def test_the_fmi3_glue_refuses_by_the_same_table(two_mass):
    with Instance3(fmus.path("TwoMass3")) as inst:
        status, logged = refusals(inst, "fmi3DoStep", DT(0.0), DT(1e-3), 1, None, None, None, None)
        assert (status, logged) == (3, ["[Error] fmi3DoStep must not be called in state "
                                        "Instantiated."])
        inst.initialize()
        status, logged = refusals(inst, "fmi3EnterInitializationMode", 0, DT(0.0), DT(0.0), 0,
                                  DT(1.0))
        assert (status, logged) == (3, ["[Error] fmi3EnterInitializationMode must not be "
                                        "called in state StepMode."])


@pytest.mark.parametrize("model, name, value, message", [
    ("TwoMass", "m1", -1.0, "parameter 'm1' = -1 kg is out of range; the model description says "
                            "m1 > 0 kg."),
    ("TwoMass", "k2", -400.0, "parameter 'k2' = -400 N/m is out of range; the model description "
                              "says k2 >= 0 N/m."),
    ("TwoMass", "rk4_max_step", 0.0, "'rk4_max_step' = 0 s is out of range; the model "
                                     "description says rk4_max_step > 0 s."),
    ("TwoBarLinkage", "a2", 0.0, "parameter 'a2' = 0 m is out of range; the model description "
                                 "says a2 > 0 m."),
    ("TwoBarLinkage", "acc_noise_std", -0.5, "'acc_noise_std' = -0.5 m/s2 is out of range; the "
                                             "model description says acc_noise_std >= 0 m/s2."),
])
@pytest.mark.parametrize("fmi_version", [2, 3])
def test_a_value_out_of_its_range_is_refused_with_the_range(model, name, value, message,
                                                            fmi_version):
    path = fmus.path(model + ("3" if fmi_version == 3 else ""))
    with (Instance(path) if fmi_version == 2 else Instance3(path)) as inst:
        with pytest.raises(FmuError, match=f"fmi{fmi_version}SetFloat64|fmi2SetReal") as refused:
            inst.set({name: value})
        assert message in str(refused.value)
        inst.initialize()  # refused, so never stored: the start value holds
        start = float(next(v.start for v in inst.md.modelVariables if v.name == name))
        get = inst.fmu.getFloat64 if fmi_version == 3 else inst.fmu.getReal
        assert get([inst.vr(name)])[0] == start


@pytest.mark.parametrize("model", ["TwoMass", "TwoMass3"])
def test_the_ranges_are_min_and_max_in_the_model_description(model):
    variables = {v.name: v for v in fmpy.read_model_description(str(fmus.path(model)))
                 .modelVariables}
    # "> 0" as the smallest normal double: FMI's min is inclusive
    for name in ("m1", "m2", "rk4_max_step"):
        assert float(variables[name].min) == sys.float_info.min, name
    for name in ("k1", "k2", "c1", "c2"):
        assert float(variables[name].min) == 0.0, name
    assert all(v.max is None for v in variables.values())
    assert variables["u1"].min is None and variables["x1"].min is None


def test_guid_mismatch_is_refused(linkage):
    inst = Instance(linkage)
    try:
        inst.fmu.guid = "{00000000-0000-0000-0000-000000000000}"
        with pytest.raises(Exception, match="Failed to instantiate"):  # fmpy's own error
            inst.fmu.instantiate(callbacks=inst.log.callbacks)
        assert "does not match this binary's GUID" in inst.log.text()
    finally:
        inst.close()


def test_any_step_size_lands_on_the_communication_point(linkage):
    """Steps below, at and above rk4_max_step give the same state at 0.01 s."""
    start = {"theta1_dev0": 0.1, "u1": 0.2}
    names = ["theta1", "theta2", "X", "Y"]
    finals = {h: run_cs(linkage, h, int(round(0.01 / h)), names, start)[-1]
              for h in (2.5e-5, 1e-4, 5e-4, 1e-3)}
    moved = np.max(np.abs(finals[1e-4] - run_cs(linkage, 1e-4, 0, names, start)[0]))
    assert moved > 1e-4
    for h, final in finals.items():
        assert np.max(np.abs(final - finals[2.5e-5])) < 1e-11, h


def test_time_advances_exactly(linkage):
    with Instance(linkage) as inst:
        inst.initialize()
        for k in range(7):
            inst.fmu.doStep(k * 3e-5, 3e-5)
        assert inst.fmu.getRealStatus(2) == pytest.approx(7 * 3e-5, abs=1e-18)
        with pytest.raises(FMICallException):
            inst.fmu.doStep(1.0, 1e-4)  # not the FMU's time
        assert "differs from the FMU's time" in inst.log.text()


def test_acceleration_feedthrough_before_a_step(linkage):
    lin = linearize(linkage)
    rows = [lin.outputs.index("acc_n"), lin.outputs.index("acc_t")]
    with Instance(linkage) as inst:
        inst.initialize()
        before = np.array(inst.get(["acc_n", "acc_t"]))
        inst.set({"u1": 0.2, "u2": -0.1})
        after = np.array(inst.get(["acc_n", "acc_t"]))
    np.testing.assert_allclose(after - before, lin.D[rows] @ [0.2, -0.1], rtol=1e-7)
    assert np.max(np.abs(after - before)) > 1e-2


def test_fmu_state_get_and_set_restores_the_trajectory(linkage):
    with Instance(linkage) as inst:
        inst.initialize({"theta1_dev0": 0.1, "acc_noise_std": 0.1})
        for k in range(10):
            inst.fmu.doStep(k * 1e-3, 1e-3)
        saved = inst.fmu.getFMUstate()
        runs = []
        for _ in range(2):
            inst.fmu.setFMUstate(saved)
            for k in range(10, 20):
                inst.fmu.doStep(k * 1e-3, 1e-3)
            runs.append(inst.get(["theta1", "acc_n", "acc_t"]))
        inst.fmu.freeFMUstate(saved)
    assert runs[0] == runs[1]  # states, time and the noise generator all restored


def test_divergence_stops_with_the_state_named(linkage):
    """A destabilizing torque makes the state overflow: fmi2Error, not silent NaN."""
    with Instance(linkage) as inst:
        inst.initialize({"Kp1": -1e12, "theta1_dev0": 1e-3})
        with pytest.raises(FmuError, match="state .theta1. became -?(inf|nan).*diverged"):
            with inst.errors("stepping"):
                for k in range(10000):
                    inst.fmu.doStep(k * 1e-2, 1e-2)
