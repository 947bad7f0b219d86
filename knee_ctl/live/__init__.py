"""The live view (`knee-ctl run --live`): the thesis's screen (Fig. 7.34) in a browser.

- [`drawn`]: a constraint drawn on the page, checked before the host may use it;
- [`feed`]: what the host loop shares with the server (one lock, for the swap's hand-over);
- [`server`]: the HTTP server (standard library) in a thread of the host process.
"""
