"""The source mesh in the stream: the connectivity block and sampling at the source vertices
(``connectivity``), and the refinement layer that carries a GOF past the geometry video's
floor (``refine``)."""
