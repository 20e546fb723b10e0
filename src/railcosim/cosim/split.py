"""Splitting a system into two subsystems by cutting one group of force elements.

=================  ==========================  ====================  ===========
split              upper subsystem             lower subsystem       cut group
=================  ==========================  ====================  ===========
``wheel_rail``     vehicle                     rail, sleepers        ``contact``
``rail_sleeper``   vehicle, rail               sleepers              ``railpad``
``sleeper_soil``   vehicle, rail, sleepers     soil                  ``ballast``
=================  ==========================  ====================  ===========

Coupling types name what each side *receives*: ``X-T`` means the upper subsystem receives
kinematics (X: it holds the cut elements, evaluates their force and sends it) and the lower
receives forces (T); ``T-X`` the reverse; ``X-X`` both receive kinematics and both hold a copy
of the cut elements (paper Eq. 6a–6b).
"""
from __future__ import annotations

from dataclasses import dataclass

SPLITS = {
    "wheel_rail": (("vehicle",), ("rail", "sleepers"), "contact"),
    "rail_sleeper": (("vehicle", "rail"), ("sleepers",), "railpad"),
    "sleeper_soil": (("vehicle", "rail", "sleepers"), ("soil",), "ballast"),
}
COUPLINGS = {"X-X": ("X", "X"), "X-T": ("X", "T"), "T-X": ("T", "X")}


@dataclass(frozen=True)
class Split:
    name: str
    upper_parts: tuple[str, ...]
    lower_parts: tuple[str, ...]
    group: str
    upper_role: str
    lower_role: str


def make_split(split: str, coupling: str) -> Split:
    """The two subsystems' parts and the role of the cut elements on each side."""
    if split not in SPLITS:
        raise ValueError(f"split: unknown {split!r}; one of {sorted(SPLITS)}")
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling: unknown {coupling!r}; one of {sorted(COUPLINGS)}")
    upper, lower, group = SPLITS[split]
    ru, rl = COUPLINGS[coupling]
    return Split(split, upper, lower, group, ru, rl)
