"""geovideo.net: HTTP streaming of .gvs files (server, range client, ABR). Not built yet."""
