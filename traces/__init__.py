"""MCAP trace writing, reading, replay and comparison.

Empty in this release: see the project's issues for the trace work that lands here.
"""
