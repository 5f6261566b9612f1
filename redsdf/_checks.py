"""A switch for the value checks on hot paths.

Fields and constraints check that their inputs are finite, and robots that configurations lie
within the joint limits; each check costs a device sync and breaks ``torch.compile`` graphs.
A caller that has already checked the values it starts from (ATACOM checks the state and
action, and afterwards the control it returns) runs the inner computation inside
:func:`inputs_checked`, which turns the inner value checks off. Shape checks always run: they
cost nothing and compile to nothing.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

_value_checks = True


def value_checks_enabled() -> bool:
    """Whether fields, constraints and robots should check their inputs' values (NaN / inf, joint limits)."""
    return _value_checks


@contextmanager
def inputs_checked() -> Iterator[None]:
    """Within this block, skip the value checks of fields, constraints and robots."""
    global _value_checks
    previous, _value_checks = _value_checks, False
    try:
        yield
    finally:
        _value_checks = previous
