"""geovideo.player: the command line now; the decode pipeline and renderer come next."""
