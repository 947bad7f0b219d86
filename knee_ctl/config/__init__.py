"""The scenario: one file format, validated at the edge and resolved to SI units.

- :mod:`scenario`: load, check every field by name, resolve; the interpreter and the target's
  arguments built from the resolved scenario.
"""
