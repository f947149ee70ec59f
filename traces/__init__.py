"""MCAP traces: one channel of float64 fields per block, one message per step.

- ``writer``: the streaming, vectorized MCAP writer the simulator uses
- ``reader``: ``read(path)`` into numpy arrays per field (``Trace``, ``TraceError``)
- ``recording``: fields of other tools' recordings (ROS 2, protobuf, JSON), ``TOPIC:PATH``
- ``recover``: a finished file from the complete chunks of a cut or killed one
- ``compare``: differences per field, aligned by name and time; overlay plots
- ``naming``: the ROS 2 names of ports; ``files``: the output-safety helpers every
  command uses; ``libraries``: the project's compiled libraries
- ``_integrity``, ``_chunks``, ``_scan``: the reader's internals

``read``, ``Trace`` and ``TraceError`` are imported from ``reader`` when first used, so
that ``import traces.files`` (a model file's writer needs it) loads no MCAP stack.
"""
__all__ = ["Trace", "TraceError", "read"]


def __getattr__(name):
    if name in __all__:
        from . import reader
        return getattr(reader, name)
    raise AttributeError(f"module 'traces' has no attribute {name!r}")
