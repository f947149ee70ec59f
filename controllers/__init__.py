"""Identification (N4SID, compliance) and LQG controller synthesis.

Empty in this release: see the project's issues for the identification and
LQG work that lands here.
"""
