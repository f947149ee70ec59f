"""``cosim paper``: its arguments (the run is ``cosim.workflows.paper.run``)."""
from ..workflows.paper import run
from .arguments import NONNEGATIVE_WHOLE


def register(sub):
    p = sub.add_parser("paper")
    p.add_argument("--quick", action="store_true",
                   help="shorter experiments and runs (under a minute), for CI and a first look")
    p.add_argument("--seed", type=NONNEGATIVE_WHOLE, default=1, help="seed of the excitation (default 1)")
    p.add_argument("-o", "--output", default="paper_output",
                   help="folder for the report, figures, traces and files (default paper_output)")
    p.add_argument("--json", action="store_true", help="print the results table as JSON on stdout")
    p.add_argument("--study", action="append", default=None, metavar="FILE",
                   help="a study file (cosim.files.study) to run instead of the bundled ones "
                        "(repeatable)")
    p.set_defaults(func=run)
