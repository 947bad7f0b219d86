"""Each role of a run as its own process, meeting the others only in the DPM (iceoryx2).

- :mod:`launcher`: ``knee-ctl run`` starts the processes, watches them and ends in the safe state;
- :mod:`target`: the DSP role with the simulated rig (the Rust fixed-rate loop);
- :mod:`host`: the PC role, the interpreter every Ts1;
- :mod:`handpiece`: the CAN bus and its devices, published as the ``handpiece`` service;
- :mod:`live`: the browser's live view, a reader of the run (only with ``--live``);
- :mod:`recorder`: run.mcap written during the run, and Foxglove live with ``--foxglove``, a
  reader of the run;
- :mod:`lockstep`: ``knee-ctl sim``, the same host cycle, handpiece step and target ticks in
  one process on simulated time;
- :mod:`cpus`, :mod:`stop`: keeping off the host's CPU, and ending cleanly on a signal.
"""
