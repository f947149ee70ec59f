"""A String output that changes at every step: the Reference-FMU Feedthrough, which copies
its String input to its String output, told the step number before each read."""
from cosim.fmi.fmi2 import FmuBlock

from support import DATA

FEEDTHROUGH = DATA / "reference_fmus" / "fmi2" / "Feedthrough.fmu"


class CountingText(FmuBlock):
    """Feedthrough whose String output at step k is ``f"step {k} é"`` (beyond ASCII)."""

    def __init__(self, name):
        super().__init__(name, FEEDTHROUGH, inputs=[], outputs=["Int32_output", "String_output"])

    def _read_texts(self, k):
        self.instance.fmu.setString([self.instance.vr("String_input")], [f"step {k} é"])
        super()._read_texts(k)
