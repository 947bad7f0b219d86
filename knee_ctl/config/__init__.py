"""The scenario: one typed, immutable schema, validated at the edge and resolved to SI units.

- :mod:`schema`: the scenario file, one frozen class per table; each field's type, unit,
  default and bounds declared once.
- :mod:`limits`: the target's limits, the one place in Python that names them.
- :mod:`check`: the schema's checks, with messages naming the field and the fix.
- :mod:`resolve`: the checks between fields and the conversion to SI; :mod:`resolved` its types.
- :mod:`load`: TOML in, `scenario.json` out and back.
- :mod:`reference`: the scenario reference (docs/scenario.md) and the JSON Schema, from the schema.
- :mod:`scenario`: the entry points, and the interpreter and the target's arguments built from
  the resolved scenario.
"""
