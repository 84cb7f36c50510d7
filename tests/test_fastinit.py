"""exoapp.fastinit: the per-tick constructors equal the dataclasses' own."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from exoapp.fastinit import fast_constructor


@dataclass(frozen=True, slots=True)
class _P:
    a: float
    b: float = 2.0
    tag: str = "x"


def test_a_slotted_frozen_dataclass_gets_the_fast_path_and_equal_objects():
    make = fast_constructor(_P)
    assert make is not _P
    p = make(1.0, 3.0, "y")
    assert p == _P(1.0, 3.0, "y") and type(p) is _P
    with pytest.raises(AttributeError):        # still frozen
        p.a = 5.0
    with pytest.raises(TypeError):             # not every field: the constructor's error
        make(1.0, 2.0, "y", 4.0)


def test_anything_else_keeps_its_constructor():
    @dataclass(frozen=True)
    class NoSlots:
        a: float

    @dataclass(frozen=True, slots=True)
    class Checked:
        a: float

        def __post_init__(self):
            if self.a < 0:
                raise ValueError("a < 0")
    assert fast_constructor(NoSlots) is NoSlots
    assert fast_constructor(Checked) is Checked


def test_the_per_tick_constructors_use_it():
    from exoapp.control.controller import ControllerInput, make_input
    from exoapp.io.channels import Command, _make_command
    from exoapp.sim.plant import _make_sample

    assert make_input is not ControllerInput and _make_command is not Command
    assert _make_sample.__doc__.startswith("Sample(")
