"""A diagram: blocks wired output port -> input port by name, and the step schedule.

Building a diagram checks every name (errors list the valid ones) and requires
every input to be connected exactly once.  Its ``coupling`` says when a block
sees the outputs of the blocks feeding it:

- ``"gauss-seidel"`` (the default): within the step.  Each block with direct
  feedthrough comes after the blocks feeding it, and its inputs are copied
  just before its output; a cycle of direct-feedthrough ports is an
  algebraic loop, reported, naming the cycle, when the diagram is built.
- ``"jacobi"``: as libcosim, ecos and ``fmpy.ssp`` do.  Every block's
  output at step k is evaluated on the inputs of step k - 1, and only then are
  the inputs of step k copied, so an FMU's output at t_k still carries the
  previous input through its feedthrough.  There are no algebraic loops.

A block that samples at its output (``samples_at_output``: a clocked FMI 3.0 FMU, whose
tick takes the inputs of t_k) gets its inputs just before its output under either
coupling; under Jacobi it then samples its feeders' outputs at t_k before its own output
acts on them, as a master with clocks does at a tick.

``schedule`` is the one definition of a step; ``cosim.master.program`` lays it out as
ops, which both executors (Python and ``cosim.master.native``) run.  Before step 0,
under Jacobi coupling, ``cosim.master.program.initial_program`` sets the inputs of
"step -1" as libcosim's initialization does; then, every step:

1. for each block of ``early``, in order: copy its inputs, if listed, then its
   output;
2. copy the inputs of ``late``;
3. record every block's outputs at t_k;
4. advance every block.
"""
from dataclasses import dataclass

from controllers.timing import COUPLINGS
from traces.naming import split_port


@dataclass
class Schedule:
    """One step (see the module docstring).  A copy is ``(dst block, input index, src block,
    output index)``: ``dst.u[i] = src.y[j]``."""

    #: [(block, copies before its output)] in evaluation order
    early: list
    #: [(block, copies)] made after every output
    late: list


class Diagram:
    """Blocks and connections; ``order`` is the evaluation order within a step.

    Parameters
    ----------
    blocks : list of Block
    connections : list of (str, str)
        ``("source_block.output_port", "destination_block.input_port")`` pairs.
    coupling : {"gauss-seidel", "jacobi"}
        When a block's inputs take the values of the step (module docstring).
    """

    def __init__(self, blocks, connections, coupling="gauss-seidel"):
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling {coupling!r} is unknown; choose one of "
                             f"{', '.join(COUPLINGS)}.")
        self.coupling = coupling
        self.blocks = {}
        for b in blocks:
            if b.name in self.blocks:
                raise ValueError(f"Two blocks are named '{b.name}'; block names must be unique.")
            if "." in b.name or not b.name:
                raise ValueError(f"block name {b.name!r}: a block name is not empty and has no "
                                 f"dot ('block.port' names split at the first dot).")
            self.blocks[b.name] = b
        self.sources = {}  # (dst block, input index) -> (src block, output index)
        for src, dst in connections:
            src_block, src_port = self._port(src, "outputs")
            dst_block, dst_port = self._port(dst, "inputs")
            key = (dst_block, dst_block.inputs.index(dst_port))
            if key in self.sources:
                raise ValueError(f"Input '{dst}' is connected twice; an input takes one source.")
            self.sources[key] = (src_block, src_block.outputs.index(src_port))
        missing = [f"{b.name}.{p}" for b in blocks for i, p in enumerate(b.inputs)
                   if (b, i) not in self.sources]
        if missing:
            raise ValueError(f"Unconnected inputs: {', '.join(missing)}. Connect each to an "
                             "output, e.g. a SignalBlock with a 'constant' signal.")
        for b in blocks:
            b.inputs_early = (b.feedthrough and coupling == "gauss-seidel") or b.samples_at_output
        self.order = self._evaluation_order()
        self.schedule = self._schedule()

    def _schedule(self):
        copies = {b: [(dst, i, src, j) for (dst, i), (src, j) in self.sources.items() if dst is b]
                  for b in self.order}
        return Schedule(early=[(b, copies[b] if b.inputs_early else []) for b in self.order],
                        late=[(b, copies[b]) for b in self.order
                              if not b.inputs_early and copies[b]])

    def _port(self, endpoint, kind):
        name, port = split_port(endpoint)
        if name not in self.blocks:
            raise ValueError(f"Unknown block '{name}' in '{endpoint}'. Blocks: "
                             f"{', '.join(self.blocks)}.")
        block = self.blocks[name]
        ports = getattr(block, kind)
        if port not in ports and port in block.string_outputs:
            raise ValueError(f"'{endpoint}' is a String output: it is recorded in the trace "
                             f"(/{name}/strings), but ports carry float64 values, so it "
                             f"cannot be connected.")
        if port not in ports:
            raise ValueError(f"Block '{name}' has no {kind[:-1]} port '{port}'. Its {kind}: "
                             f"{', '.join(ports) or 'none'}.")
        return block, port

    def feeders(self, block):
        """Blocks whose outputs ``block`` reads within the same step (feedthrough)."""
        if not block.inputs_early:
            return []
        return list(dict.fromkeys(src for (dst, _), (src, _) in self.sources.items()
                                  if dst is block))

    def _evaluation_order(self):
        order, placed, visiting = [], set(), []

        def visit(block):
            if block.name in placed:
                return
            if block in visiting:
                cycle = visiting[visiting.index(block):] + [block]
                raise ValueError(self._loop_message(cycle))
            visiting.append(block)
            for src in self.feeders(block):
                visit(src)
            visiting.pop()
            placed.add(block.name)
            order.append(block)

        for b in self.blocks.values():
            visit(b)
        return order

    def _loop_message(self, cycle):
        """Why ``cycle`` (blocks, the first repeated last) cannot be ordered, and what to do."""
        names = " -> ".join(b.name for b in cycle)
        clocked = [b.name for b in cycle if b.samples_at_output]
        if not clocked:
            return (f"Algebraic loop (a cycle of direct-feedthrough ports): {names}. Make one "
                    f"block in it strictly proper (D = 0).")
        if self.coupling == "gauss-seidel":
            return (f"Algebraic loop: {names}. {clocked[0]} samples its inputs at its clock's "
                    f"tick, before its output acts, so its feeders' outputs must not wait for "
                    f"it: use coupling = \"jacobi\".")
        return (f"Algebraic loop: {names}. {', '.join(clocked)} sample(s) their inputs at "
                f"their clock's tick, each after the outputs it reads, so clocked blocks "
                f"cannot sample each other in a cycle; put a block without feedthrough that "
                f"is not clocked between them.")
