"""A diagram: blocks wired output port -> input port by name.

Building a diagram checks every name (errors list the valid ones), requires
every input to be connected exactly once, and orders the blocks so that each
block with direct feedthrough comes after the blocks feeding it (Gauss-Seidel
within a step).  A cycle of direct-feedthrough ports is an algebraic loop; it
is reported, naming the cycle, when the diagram is built.
"""


def _split(endpoint):
    block, dot, port = endpoint.partition(".")
    if not dot or not block or not port:
        raise ValueError(f"'{endpoint}' is not of the form 'block.port'.")
    return block, port


class Diagram:
    """Blocks and connections; ``order`` is the evaluation order within a step.

    Parameters
    ----------
    blocks : list of Block
    connections : list of (str, str)
        ``("source_block.output_port", "destination_block.input_port")`` pairs.
    """

    def __init__(self, blocks, connections):
        self.blocks = {}
        for b in blocks:
            if b.name in self.blocks:
                raise ValueError(f"Two blocks are named '{b.name}'; block names must be unique.")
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
        self.order = self._evaluation_order()

    def _port(self, endpoint, kind):
        name, port = _split(endpoint)
        if name not in self.blocks:
            raise ValueError(f"Unknown block '{name}' in '{endpoint}'. Blocks: "
                             f"{', '.join(self.blocks)}.")
        block = self.blocks[name]
        ports = getattr(block, kind)
        if port not in ports:
            raise ValueError(f"Block '{name}' has no {kind[:-1]} port '{port}'. Its {kind}: "
                             f"{', '.join(ports) or 'none'}.")
        return block, port

    def feeders(self, block):
        """Blocks whose outputs ``block`` reads within the same step (feedthrough)."""
        if not block.feedthrough:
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
                raise ValueError("Algebraic loop (a cycle of direct-feedthrough ports): "
                                 + " -> ".join(b.name for b in cycle)
                                 + ". Make one block in it strictly proper (D = 0).")
            visiting.append(block)
            for src in self.feeders(block):
                visit(src)
            visiting.pop()
            placed.add(block.name)
            order.append(block)

        for b in self.blocks.values():
            visit(b)
        return order
