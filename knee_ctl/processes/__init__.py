"""Each role of a run as its own process, meeting the others only in the DPM (iceoryx2).

- :mod:`launcher`: ``knee-ctl run`` starts the processes, watches them and ends in the safe state;
- :mod:`target`: the DSP role with the simulated rig (the Rust fixed-rate loop);
- :mod:`host`: the PC role, the interpreter every Ts1;
- :mod:`lockstep`: ``knee-ctl sim``, the same host cycle and target ticks in one process on
  simulated time.
"""
