"""A fast positional constructor for the frozen, slotted dataclasses built every control
tick (the sample, the controller's input, the command).

A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``;
:func:`fast_constructor` fills the slots through their descriptors instead (about twice as
fast). It is used only for a plain slotted dataclass without ``__post_init__`` (checked
here; each use is tested equal to the constructor), else it is the constructor itself.
Every field is given, positionally, in field order.
"""

from __future__ import annotations

import dataclasses

__all__ = ["fast_constructor"]


def fast_constructor(cls):
    """``cls(*values)`` (all fields, in order), fast where that is safe (module doc)."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    try:
        ok = tuple(cls.__slots__) == names and not hasattr(cls, "__post_init__")
        setters = tuple(getattr(cls, n).__set__ for n in names)
    except (AttributeError, TypeError):
        ok = False
    if not ok:
        return cls
    new = object.__new__

    def make(*values):
        if len(values) != len(setters):
            return cls(*values)             # the constructor's own error
        obj = new(cls)
        for put, v in zip(setters, values):
            put(obj, v)
        return obj
    make.__doc__ = f"{cls.__name__}(*values), through its slots (exoapp.fastinit)"
    return make
