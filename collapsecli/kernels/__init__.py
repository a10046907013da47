"""Compiled numba kernels: float64 arrays and scalars only, no Python objects, no mutable globals.

Every kernel here has a slow, generic twin in :mod:`collapsecli.core` that the tests hold it against.
"""
