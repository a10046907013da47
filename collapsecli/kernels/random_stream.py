"""numpy's SFC64 bit generator, its uniform and its standard normal, inlined in numba (stream ``disks2d/2``).

A ``numpy.random.Generator`` passed to numba draws through the bit generator's function pointers: ~6.6 ns per
uniform and ~5 ns per normal on the 2-core machine, against ~1 ns for the arithmetic of one SFC64 step. Here the
generator's state is four uint64 numbers held in local variables of the trial loop, and every helper takes and
returns them (DESIGN.md section 6: numbers, not work arrays, on the hot path).

The numbers are numpy's own, bit for bit (tests draw from ``numpy.random.Generator(numpy.random.SFC64(...))``
beside these functions):

- :func:`sfc64_next`: one step of SFC64 (Chris Doty-Humphrey's small fast counting generator), as numpy's
  ``sfc64_next``: ``out = a + b + counter``, ``counter += 1``, ``a = b ^ (b >> 11)``, ``b = c + (c << 3)``,
  ``c = rotl(c, 24) + out`` (all mod 2^64). The state starts as numpy seeds it (:func:`collapsecli.core.trials.
  chunk_state` reads ``SFC64(SeedSequence(...)).state``, which includes numpy's warm-up rounds).
- :func:`uniform`: ``Generator.random()``, ``(out >> 11) * 2^-53`` in [0, 1).
- :func:`standard_normal`: ``Generator.standard_normal()``, numpy's 256-layer ziggurat with its tables (taken from
  numba, which carries numpy's ``ki_double``, ``wi_double``, ``fi_double``), its exponential tail beyond
  ``r = 3.654...`` and its wedge test. The sign is applied as a product with +-1.0 (exact) rather than a branch:
  the sign bit is random, and a branch on it is mispredicted half of the time (~2.5 ns a normal).

With ``NUMBA_DISABLE_JIT=1`` the same code runs on numpy uint64 scalars, whose additions wrap like the compiled
ones but warn on overflow: the callers run it under ``numpy.errstate(over="ignore")``.
"""

import math

import numpy as np
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r

from collapsecli.kernels.jit import kernel

# uint64 constants: numba types a bare int literal mixed with uint64 as float64 (and int64 & uint64 as int64)
_ONE = np.uint64(1)
_SHIFT_3 = np.uint64(3)
_SHIFT_8 = np.uint64(8)
_SHIFT_9 = np.uint64(9)
_SHIFT_11 = np.uint64(11)
_SHIFT_24 = np.uint64(24)
_SHIFT_40 = np.uint64(40)
_LOW_BYTE = np.uint64(0xFF)
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
#: 2^-53: a 53-bit integer times this is a double in [0, 1).
_TWO_M53 = 1.0 / 9007199254740992.0

#: numpy's ziggurat tables (read-only copies; ki as int64 so that the comparison is of two signed 52-bit numbers).
_KI = np.ascontiguousarray(ki_double.astype(np.int64))
_WI = np.ascontiguousarray(wi_double, dtype=np.float64)
_FI = np.ascontiguousarray(fi_double, dtype=np.float64)
for _table in (_KI, _WI, _FI):
    _table.flags.writeable = False
_R = float(ziggurat_nor_r)
_INV_R = float(ziggurat_nor_inv_r)


@kernel(inline="always")
def sfc64_next(a, b, c, counter):
    """One SFC64 step: ``(out, a, b, c, counter)``, all uint64 (numpy's ``sfc64_next``)."""
    out = a + b + counter
    counter = counter + _ONE
    a = b ^ (b >> _SHIFT_11)
    b = c + (c << _SHIFT_3)
    c = ((c << _SHIFT_24) | (c >> _SHIFT_40)) + out
    return out, a, b, c, counter


@kernel(inline="always")
def uniform(a, b, c, counter):
    """A double uniform in [0, 1) as ``Generator.random()`` draws it: ``(u, a, b, c, counter)``."""
    out, a, b, c, counter = sfc64_next(a, b, c, counter)
    return np.int64(out >> _SHIFT_11) * _TWO_M53, a, b, c, counter


@kernel(inline="always")
def standard_normal(a, b, c, counter):
    """A standard normal as ``Generator.standard_normal()`` draws it (ziggurat): ``(z, a, b, c, counter)``."""
    while True:
        bits, a, b, c, counter = sfc64_next(a, b, c, counter)
        layer = np.int64(bits & _LOW_BYTE)
        sign = np.int64((bits >> _SHIFT_8) & _ONE)
        mantissa = np.int64((bits >> _SHIFT_9) & _MANTISSA)
        z = (mantissa * _WI[layer]) * np.float64(1 - 2 * sign)
        if mantissa < _KI[layer]:  # inside the layer's rectangle: ~99% of the draws
            return z, a, b, c, counter
        if layer == 0:  # the tail beyond r, by Marsaglia's exponential method
            while True:
                u1, a, b, c, counter = uniform(a, b, c, counter)
                u2, a, b, c, counter = uniform(a, b, c, counter)
                xx = -_INV_R * math.log1p(-u1)
                yy = -math.log1p(-u2)
                if yy + yy > xx * xx:
                    tail = _R + xx
                    return (-tail if (mantissa >> 8) & 1 else tail), a, b, c, counter
        else:  # the wedge between the rectangle and the density
            u, a, b, c, counter = uniform(a, b, c, counter)
            if (_FI[layer - 1] - _FI[layer]) * u + _FI[layer] < math.exp(-0.5 * z * z):
                return z, a, b, c, counter
