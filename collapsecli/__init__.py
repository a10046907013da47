"""collapse: inelastic collapse of rough inelastic disks (Schorghofer & Zhou, Phys. Rev. E 54, 1996).

Layers (imports point downwards only): ``kernels`` (numba) <- ``core`` (physics) <- ``io``, ``plot`` <- ``cli``.
"""

__version__ = "0.2.0"
