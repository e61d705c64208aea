"""GLSL shaders of the player, loaded by path (``importlib.resources``)."""
