"""The 26 body measurements of a body in the template topology (ANSUR II conventions, mm).

Measuring is two steps, so that a fixed definition can be differentiated:

1. :func:`locate` finds, on this body, the geometric definition of every
   measurement (:mod:`.definitions`): a :class:`.gauges.Gauge` holding points
   that are fixed linear combinations of the vertices (landmark vertices,
   joint centres, points on template edges where a plane cuts them,
   :mod:`.geometry`) and how to reduce them to a number.
2. :meth:`Gauge.evaluate` turns vertices into millimetres with that fixed
   definition (height, distance, polyline, convex-hull perimeter, breadth).

The body may stand anywhere with any heading about Z: it is first aligned to
the template by a rigid motion (rotation about Z + translation, least squares
over all vertices; a mirrored body is mirrored back first); gauges are expressed in the input's own frame.  Left and
right limb measurements are the mean of both sides.  Definitions are listed
in ``docs/measurements.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .definitions import get_measurer
from .gauges import KINDS, Gauge, evaluate_all
from .meshio import check_vertices

__all__ = ["KINDS", "Contour", "Gauge", "locate", "measure", "measure_with_contours"]


@dataclass(frozen=True)
class Contour:
    """Display geometry of one measurement: polylines (k, 3) metres in the input frame, one per side."""

    key: str
    closed: bool
    polylines: tuple


def locate(vertices, *, upright: bool = True) -> dict:
    """Per key (``keys.KEYS`` order) the :class:`Gauge` of this body; vertices (13380, 3) metres.

    ``upright=False`` skips the lying-down check (bodysize's own bodies, see
    :func:`.meshio.check_vertices`).
    """
    v = check_vertices(vertices, "body", upright=upright)
    return get_measurer().locate(v)


def measure(vertices, *, upright: bool = True) -> dict[str, float]:
    """The 26 measurements in millimetres, ``keys.KEYS`` order; vertices (13380, 3) metres."""
    v = check_vertices(vertices, "body", upright=upright)
    return evaluate_all(get_measurer().locate(v), v)


def measure_with_contours(vertices, *, upright: bool = True) -> tuple[dict[str, float], dict[str, Contour]]:
    """(values mm, {key: Contour}) with contours in the input's own frame (metres); ``upright`` as in :func:`locate`."""
    v = check_vertices(vertices, "body", upright=upright)
    gauges = get_measurer().locate(v)
    values = evaluate_all(gauges, v)
    contours = {k: Contour(k, g.closed, g.polylines(v)) for k, g in gauges.items()}
    return values, contours
