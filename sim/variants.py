"""The paper experiment's variants, defined once: names, what each runs, how it is labelled.

:mod:`sim.reproduce` runs them, :mod:`sim.plots` draws them,
:mod:`sim.render.video` captions them, :mod:`sim.findings` tabulates them.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, NamedTuple


class Variant(NamedTuple):
    """One curve of the paper's Figures 6-8.

    Attributes:
        controller: controller name (:data:`controllers.CONTROLLER_NAMES`).
        damper: damper mode.
        label: legend label of the figures.
        short_label: caption in videos.
        style: matplotlib line style (colour, width, dashes).
    """

    controller: str
    damper: str
    label: str
    short_label: str
    style: MappingProxyType[str, Any]


def _style(**kw: Any) -> MappingProxyType[str, Any]:
    return MappingProxyType(kw)


# The paper's curve 1 is passive and curve 2 fuzzy.
VARIANTS: MappingProxyType[str, Variant] = MappingProxyType(
    {
        "passive": Variant(
            "passive", "ideal", "1: passive", "passive", _style(color="#1f77b4", lw=1.4)
        ),
        "fuzzy_ideal": Variant(
            "fuzzy", "ideal", "2: fuzzy (ideal force, as the paper)", "fuzzy (ideal)",
            _style(color="#d62728", lw=1.4),
        ),
        "fuzzy_mr": Variant(
            "fuzzy", "mr", "fuzzy through the MR damper", "fuzzy (MR)",
            _style(color="#2ca02c", lw=1.2, ls="--"),
        ),
    }
)  # fmt: skip
"""Variant name -> :class:`Variant`, in the order they are compared (passive first)."""

__all__ = ["VARIANTS", "Variant"]
