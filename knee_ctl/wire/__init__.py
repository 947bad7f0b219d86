"""The DPM's formats as the host sees them (the Rust layout is the source).

- :mod:`messages`: the command the host writes and the state it reads, as named vectors;
- :mod:`layout_table`: the byte layout as a Markdown table (``knee-ctl layout``).
"""
