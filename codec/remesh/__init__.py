"""From an animated mesh to a geometry video's grid (paper, Sect. 2): one cut for all frames
(``cut``), the stretch-minimizing map onto the square (``parametrize``), the N x N sampling
(``sampling``) and several parts packed into one grid (``charts``)."""
