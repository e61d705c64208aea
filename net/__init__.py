"""geovideo.net: .gvs files over HTTP.

``server`` serves a folder with byte ranges, ETags, CORS and per-client bandwidth
shaping (``shaping``: rates, traces, token bucket); ``client`` fetches ranges, ``abr`` holds
the rules that size them, ``session`` plays a stream out, ``simulate`` does the same in
simulated time and ``qoe`` scores a session.
"""


class StreamError(Exception):
    """A clip could not be fetched: an HTTP error, a malformed file, a file that changed on
    the server, or a server that stayed unreachable through every retry."""
