"""Run-constant arguments of a compiled step kernel, held as one numba object.

Each array argument of a compiled call costs about 0.1 us per call (numba's type dispatch,
then the array's unboxing) and a typed ``Dict`` about 0.9 us; the kernels of the step loop
take some 20-30 tables that stay the same all run (updated in place, never replaced). A
StructRef holding them is one argument (about 0.6 us, whatever it holds), and its fields are
the same arrays and dict as the Python objects it was built from: what a kernel writes into
them the Python side sees, and the other way round.

A module defines its own (cached kernels need the type at module level):

    @structref.register
    class FooArgsType(ArgsType): pass

    class FooArgs(ArgsProxy):
        FIELDS = FIELD_NAMES

    structref.define_proxy(FooArgs, FooArgsType, FIELD_NAMES)

    @njit(cache=True)
    def _new_foo_args(*args):
        return FooArgs(*args)

    FooArgs.build = staticmethod(_new_foo_args)

The constructor is the module's own cached function: numba's (``StructRefProxy.__new__``)
is compiled again in every process, about 1 s for a type of 20-30 fields, and every CLI
run, bench measurement and sweep worker is a fresh process.
"""

from __future__ import annotations

from collections.abc import Callable

from numba import types
from numba.experimental import structref


class ArgsType(types.StructRef):
    """Base of the StructRef types of kernel arguments (fields typed by their values)."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class ArgsProxy(structref.StructRefProxy):
    """The Python side of kernel arguments: built from the values of ``FIELDS`` (in order),
    which stay readable as attributes (the same objects the compiled side holds)."""

    FIELDS: tuple[str, ...] = ()
    #: The type's cached compiled constructor (``FIELDS`` in order -> a boxed instance).
    build: Callable[..., ArgsProxy]

    def __new__(cls, *args):
        self = cls.build(*args)
        self.__dict__.update(zip(cls.FIELDS, args, strict=True))
        return self
