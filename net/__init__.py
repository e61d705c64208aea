"""geovideo.net: .gvs files over HTTP.

``server`` serves a folder with byte ranges, ETags, CORS and per-connection bandwidth
shaping (``shaping``: rates, traces, token bucket). The range-fetching client and its ABR
rule come next.
"""
