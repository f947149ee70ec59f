"""A small campaign of the bundled linkage closed loop, for the campaign tests."""
import shutil

from cosim.files.examples import EXAMPLES

STOP, LAST = 0.3, 0.1  # [s] per sample, and the window of the tracking RMS
VARY = ['"blocks.plant.parameters.m2" = { uniform = [1.8, 2.2] }',
        '"blocks.plant.parameters.acc_n_scale_error" = { normal = [0.0, 0.03] }']


def campaign_file(folder, vary, samples=6, stop=STOP, extra=""):
    """A campaign of the bundled linkage closed loop, copied into ``folder``."""
    shutil.copy(EXAMPLES / "linkage_closed_loop.toml", folder / "loop.toml")
    shutil.copy(EXAMPLES / "linkage_controller.json", folder)
    path = folder / "campaign.toml"
    lines = ['system = "loop.toml"', f"stop_time = {stop}", "seed = 7", extra]
    if samples is not None:
        lines.append(f"samples = {samples}")
    lines += ["[vary]", *vary, "[metrics]",
              'tracking = { positions = ["plant.X", "plant.Y"], references = ["reference.r1", '
              f'"reference.r2"], last = {LAST} }}']
    path.write_text("\n".join(lines) + "\n")
    return path
