"""The live view (`knee-ctl run --live`): the thesis's screen (Fig. 7.34) in a browser, run as
its own process (knee_ctl.processes.live), a reader of the DPM.

- [`drawn`]: a constraint drawn on the page, checked before it is sent (and again by the host);
- [`pump`]: the process's end of the DPM: state and host cycles in, drawings out, answers back;
- [`feed`]: what the pump shares with the server (one lock, for a drawing's hand-over);
- [`server`]: the HTTP server (standard library) in threads of the live view's process.
"""
