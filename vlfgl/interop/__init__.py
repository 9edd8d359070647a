"""Bridges to the libraries users already have: each submodule imports its library inside
its functions, so ``import vlfgl`` loads none of them.

- ``pyrender``: the reference rasteriser that vlfgl.compare checks vlfgl's images against.
"""
