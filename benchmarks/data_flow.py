"""Where the parameter of ``cosim identify`` goes: the modules of ours that handle it, in order.

    python benchmarks/data_flow.py [TARGET [OPTION ...]] [--list]

Runs ``cosim identify TARGET -o <temporary file> OPTION ...`` in this process
(``cosim.cli.main``, the console script's entry point; TARGET by default
``linkage_identification``, its whole experiment) under a profile hook
(``sys.setprofile``), and follows TARGET and what it becomes, by identity: the text
itself, the command line holding it (``argparse.Namespace``), the system file the
text names (what ``cosim.files.examples.resolve`` returns), and every ``System``,
``Study`` and experiment record (``controllers.experiment.Experiment``) that a call
carrying one of these returns.

- An *entry*: a call of a function of ours (cosim, controllers, traces; a method or a
  property too) with one of these among its arguments (``self`` included, and one level
  into ``*args``, ``**kwargs``, lists, tuples and dicts), made from another module: a
  module calling its own functions is its own work, not the data moving.
- A *stage*: an entry during which the data enters another module; the other entries
  are *leaves*, which answer and hand nothing on (a record's accessors, a resolver).
- A *stay*: consecutive entries into one module.  A *return*: a stay in a module that an
  earlier stay had left.

Printed: the stays and returns of the stages (target: no return), the same over every
entry but the leaf utilities ``LEAVES``, and how often a study file and a system file
are parsed.  ``--list`` prints every stay.  The command's own output is discarded.
"""
import argparse
import contextlib
import io
import os
import sys
import tempfile
from collections import Counter
from pathlib import Path

from controllers.experiment import Experiment
from cosim.cli import main as cosim_main
from cosim.files import study as studies
from cosim.files import system as systems

OURS = ("cosim", "controllers", "traces")
#: Leaf utilities, left out of the figure over every entry: progress lines, output-file
#: checks and figures, command-line types, port names.
LEAVES = {"controllers.progress", "traces.files", "cosim.cli.arguments", "traces.naming"}
#: What the target becomes, followed by identity.
KINDS = (systems.System, studies.Study, Experiment)
#: The function that turns the target's text into its system file's path.
RESOLVER = ("cosim.files.examples", "resolve")
#: The functions that parse a file, counted apart.
PARSERS = {("cosim.files.study", "load_study"): "study files",
           ("cosim.files.system", "load_system_file"): "system files"}
VARARGS, VARKEYWORDS = 0x04, 0x08  # inspect.CO_VARARGS, inspect.CO_VARKEYWORDS


def _module(frame):
    name = frame.f_globals.get("__name__", "")
    return name if name.split(".")[0] in OURS else None


class Follower:
    """The profile hook: each entry that carries the data, in call order, with whether
    it handed the data on (a stage)."""

    def __init__(self, target):
        self.followed = {}
        self.follow(target)
        self.carrying = set()   # frames of the calls carrying the data, until they return
        self.open = {}          # frame -> index in ``entries``, of the entries not returned
        self.entries = []       # [module, function, hands the data on]
        self.parsed = Counter()

    def follow(self, value):
        self.followed[id(value)] = value  # kept alive: no other object can take its id

    def carries(self, value, depth=1):
        if isinstance(value, argparse.Namespace):
            value = vars(value)
        elif isinstance(value, (str, os.PathLike, *KINDS)):
            return id(value) in self.followed
        if depth and isinstance(value, (list, tuple)):
            return any(self.carries(v, depth - 1) for v in value)
        if depth and isinstance(value, dict):
            return any(self.carries(v, depth - 1) for v in value.values())
        return False

    def __call__(self, frame, event, arg):
        if event == "call":
            self._called(frame)
        elif event == "return" and id(frame) in self.carrying:
            self.carrying.discard(id(frame))
            self.open.pop(id(frame), None)
            for value in arg if isinstance(arg, tuple) else (arg,):
                if isinstance(value, KINDS):
                    self.follow(value)
            if (_module(frame), frame.f_code.co_name) == RESOLVER and arg is not None:
                self.follow(arg)  # the system file the text names

    def _called(self, frame):
        module = _module(frame)
        if module is None:
            return
        code = frame.f_code
        parser = PARSERS.get((module, code.co_name))
        if parser:
            self.parsed[parser] += 1
        count = code.co_argcount + code.co_kwonlyargcount
        count += bool(code.co_flags & VARARGS) + bool(code.co_flags & VARKEYWORDS)
        local = frame.f_locals
        if not any(self.carries(local[n]) for n in code.co_varnames[:count] if n in local):
            return
        self.carrying.add(id(frame))
        caller = frame.f_back
        while caller is not None and _module(caller) is None:
            caller = caller.f_back
        if caller is not None and _module(caller) == module:
            return
        outer = frame.f_back  # the entry this one is made within hands the data on
        while outer is not None and id(outer) not in self.open:
            outer = outer.f_back
        if outer is not None:
            self.entries[self.open[id(outer)]][2] = True
        self.open[id(frame)] = len(self.entries)
        self.entries.append([module, getattr(code, "co_qualname", code.co_name), False])


def stays(entries):
    """[(module, [functions])]: consecutive entries into one module."""
    out = []
    for module, function, _ in entries:
        if out and out[-1][0] == module:
            out[-1][1].append(function)
        else:
            out.append((module, [function]))
    return out


def returns(runs):
    """The indexes and modules of the stays in a module an earlier stay had left."""
    seen, back = set(), []
    for i, (module, _) in enumerate(runs):
        if module in seen:
            back.append((i, module))
        seen.add(module)
    return back


def follow(target, options):
    """(Follower, exit code) of ``cosim identify target options`` in this process."""
    follower = Follower(target)
    with tempfile.TemporaryDirectory() as folder:
        argv = ["identify", target, "-o", str(Path(folder) / "model.json"), *options]
        quiet = io.StringIO()
        with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
            sys.setprofile(follower)
            try:
                code = cosim_main(argv)
            finally:
                sys.setprofile(None)
    return follower, code


def report(what, entries, listed):
    """Print the stays and returns of ``entries`` (every stay too, if ``listed``)."""
    runs = stays(entries)
    back = returns(runs)
    print(f"  {what}: {len(runs)} stays in {len({m for m, _ in runs})} modules, {len(back)} "
          f"returns to a module already left" + (": " + ", ".join(
              f"{m} {n}" for m, n in Counter(m for _, m in back).most_common()) if back else ""))
    if listed:
        returned = {i for i, _ in back}
        for i, (module, functions) in enumerate(runs):
            print(f"    {i + 1:3d}. {module}: {', '.join(dict.fromkeys(functions))}"
                  + ("  <- return" if i in returned else ""))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("target", nargs="?", default="linkage_identification")
    parser.add_argument("--list", action="store_true", help="print every stay")
    args, options = parser.parse_known_args()
    # a string object of its own, as one from sys.argv is, followed by identity
    follower, code = follow("".join(list(args.target)), options)
    if code:
        raise SystemExit(f"cosim identify {args.target} failed (exit code {code})")
    print(f"cosim identify {' '.join([args.target, *options])}: {len(follower.entries)} entries")
    report("stages (entries that hand the data on; target: no return)",
           [e for e in follower.entries if e[2]], args.list)
    report(f"every entry but the leaf utilities {', '.join(sorted(LEAVES))}",
           [e for e in follower.entries if e[0] not in LEAVES], args.list)
    print("  parsed: " + ", ".join(f"{n} {k}" for k, n in sorted(follower.parsed.items())))


if __name__ == "__main__":
    main()
