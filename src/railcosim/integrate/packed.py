"""A compiled kernel's bound arguments as one object: a call converts one structure, not arrays.

Numba converts every array argument of a call from Python (~0.1 µs each).  A :class:`Packed`
holds a tuple of arrays and numbers in a numba structure: a kernel taking it as one argument
reads them with ``a, b, c = p.args``.  The arrays are shared, not copied: writes on either side
are seen by the other, so pack the arrays a kernel keeps (state, buffers) once, at binding.
"""
from __future__ import annotations

from numba import njit, types
from numba.experimental import structref


@structref.register
class PackedType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Packed(structref.StructRefProxy):
    """``Packed(args)``: the tuple ``args`` as one compiled structure (``p.args`` in a kernel)."""

    def __new__(cls, args: tuple):
        return _new(tuple(args))  # cached (numba's default constructor compiles per process)


structref.define_proxy(Packed, PackedType, ["args"])


@njit(cache=True)
def _new(args):
    return Packed(args)
