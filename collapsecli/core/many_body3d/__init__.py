"""Many-body event-driven simulation of rough inelastic spheres in a periodic cube (``collapse many-body --dim 3``).

N spheres (radius 1, mass 1, moment q, vector spins; DESIGN.md section 6, 3D) in a periodic cube of side
``L = (4 pi N / (3 nu))^(1/3)`` at volume fraction ``nu``, with the rule of ``kernels/collision3d.py``.

- :mod:`.scene` - the cube and its cells, :class:`SphereState`, :func:`initial_state3d`, :func:`check_state3d`;
- :mod:`.kinetic` - Carnahan-Starling, Enskog, the Huthmann-Zippelius cooling and R*;
- :mod:`.engine` - :class:`Engine3D` and its checkpoint;
- :mod:`.twin` - :func:`brute_force_run3d`, the O(N^2) twin;
- :mod:`.driver` - :func:`simulate3d` -> :class:`ManyBodyResult3D`;
- :mod:`.analysis` - the collapse line in 3D.

Temperatures per degree of freedom: ``T_tr = sum |v|^2 / (3N)``, ``T_rot = q sum |w|^2 / (3N)``.
"""
