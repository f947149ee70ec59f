"""The output-error refinement of N4SID models from white-noise experiments
(controllers.output_error, controllers.estimator.refined): it brings the compliance closer
to the FMU's linearization, and the model kept is never worse than N4SID's on held-out
data."""
import numpy as np
import pytest

from controllers import output_error
from controllers.estimator import refined
from controllers.holdout import HoldoutFit, holdout_fit, significantly_worse
from controllers.identify import estimate_n4sid
from controllers.validation import validation_report
from cosim.workflows.experiment import run_system_excitation
from cosim.workflows.identification import plant_system
from cosim.workflows.linearize import true_model

TS = 1e-4


def experiment(plant, sigma, seconds, seed, amplitude):
    system = plant_system(plant, parameters={"acc_noise_std": sigma, "acc_noise_seed": seed})
    return run_system_excitation(system, kind="white", amplitude=amplitude, duration=seconds,
                                 hold=100, seed=seed)


@pytest.mark.parametrize("plant, sigma, seconds, amplitude, frequencies, integral", [
    ("TwoMass", 0.03, 20.0, 1.0, [1.0, 2.0], False),
    pytest.param("TwoBarLinkage", 0.001, 50.0, 0.1, [3.18, 6.36], True,
                 marks=pytest.mark.slow),
])
def test_refinement_brings_the_compliance_closer_and_is_kept_only_if_no_worse(
        plant, sigma, seconds, amplitude, frequencies, integral):
    record = experiment(plant, sigma, seconds, 1, amplitude)
    model, _ = estimate_n4sid(record)
    validation = experiment(plant, sigma, 10.0, 2, amplitude)
    kept, fit = refined(model, record, lambda m: holdout_fit(m, validation), integral)
    report = kept.provenance["refinement"]
    start = holdout_fit(model, validation)
    assert not significantly_worse(fit, start)[0]            # never worse
    truth = true_model(plant, TS)
    before = validation_report(model, truth, plant, frequencies).compliance
    after = validation_report(kept, truth, plant, frequencies).compliance
    assert report["kept"] == "output error", report
    assert max(after.at.values()) < 0.5 * max(before.at.values()), (before.at, after.at)
    assert after.pointwise_max < before.pointwise_max


def test_a_worse_refinement_is_not_kept():
    """A hold-out judge whose data the start fits exactly: the N4SID model stays, and says
    why; and a difference within the noise is no evidence either way."""
    record = experiment("TwoMass", 0.03, 10.0, 1, 1.0)
    model, _ = estimate_n4sid(record)
    rng = np.random.default_rng(0)
    y_start = rng.standard_normal((500, 2))
    y_other = y_start + 0.1 * rng.standard_normal((500, 2))
    judge = lambda m: HoldoutFit([99.0] * 2, 500, ["a", "b"], 1, series=(
        y_start + 0.01 * rng.standard_normal((500, 2)), y_start if m is model else y_other))
    kept, fit = refined(model, record, judge)
    assert kept is model and kept.provenance["refinement"]["kept"] == "N4SID"
    noise = 0.5 * rng.standard_normal((500, 2))
    a = HoldoutFit([0.0] * 2, 500, ["a", "b"], 1, series=(y_start + noise, y_start))
    b = HoldoutFit([0.0] * 2, 500, ["a", "b"], 1, series=(y_start + noise,
                                                                y_start + 1e-3))
    assert not significantly_worse(b, a)[0]


def test_refinement_needs_a_held_excitation():
    record = experiment("TwoMass", 0.0, 10.0, 1, 1.0)
    model, _ = estimate_n4sid(record)
    record.hold = 1
    with pytest.raises(ValueError, match="not held"):
        output_error.refine(model, record)
