"""Fast preview bodies for live editing: the vertex regression's body, or the shape model linearised.

While a panel field is dragged, the body follows the values at once.  A model
file with a vertex regression (:mod:`.vertex_regression`, every default model)
gives it exactly: one product of the 26 values (~1 ms), the body the unrefined
body at rest grows from.  A model without one (trained from fewer than 100
meshes) has only the shape model, whose exact body (predict, code, decode:
~40-250 ms, nearly all of it the decoder's rotation solve) is too slow to
follow the mouse; it is linearised as follows.  As a function of the given values ``g`` the body
``x(g)`` is smooth, and near an exactly decoded *anchor* ``(g0, x0)`` it is
``x0 + sum_k J_k (g_k - g0_k)``, ``J_k`` the (13380, 3) change per unit of key
``k``.  A column ``J_k`` is learned from the first exact decode after ``k``
changed (the secant); from then on a change of ``k`` costs a prediction and
one multiply-add.  Measured on the female model (anchor stature 1700 mm,
waist 800 mm; ``scripts/bench_live.py --accuracy``): stature +-20 mm is within
0.02 mm of the exact body at every vertex, +-50 mm within 0.2 mm, +-100 mm
within 0.8 mm.

So a preview is used only within :data:`TRUST` of the anchor, with the same
given keys and the same generator; anything else (another key set, a jump
further than that, the first change of a key) is decoded exactly and
becomes the new anchor.  :meth:`Preview.exact` decodes exactly.

The body at rest (:meth:`Preview.settled`, live mode's once the values are
still) is ``Generator.generate(given, refine=False)``'s: the vertex regression's
body (or, where that misses, the shape-model body) moved onto its targets by the
measurement feedback (:meth:`.generate.Generator.calibrate`), the body the command
line's ``generate --no-refine`` makes.  Its offset from the preview's own body there
is kept and added to every body until the next one at rest (a drag, a lock
toggled, another key set), so the body does not first fall back by the offset's
millimetres (up to centimetres far from the population) and then snap again: the
offset changes smoothly with the 26 values, whichever of them are given, and the
body at rest replaces the estimate once they are still.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .keys import KEYS, UNIT

TRUST = {"mm": 50.0, "kg": 5.0}  # largest step from the anchor a preview may take, per unit


@dataclass
class _Anchor:
    given: dict  # {key: value} the exact body was decoded for
    vertices: np.ndarray  # (13380, 3) float64 metres, on the floor
    columns: dict = field(default_factory=dict)  # {key: (13380, 3) metres per unit of the key}


class Preview:
    """Preview bodies of one :class:`.generate.Generator` (its vertex regression, else its shape model).

    ``body(given)`` -> (vertices (13380, 3) float64 metres on the floor,
    recovery.Prediction, exact: bool) while values change; ``settled(given)`` ->
    the GeneratedBody at rest.  Not thread-safe (one per generator, used from
    Blender's main thread).
    """

    def __init__(self, generator):
        self.generator = generator
        self._anchor: _Anchor | None = None
        # (13380, 3) metres: the last body at rest minus the preview's own body there
        self._offset: np.ndarray | None = None
        self.owner = None  # whose body the offset is (live mode: the body object's name), or None
        self.exact_decodes = 0  # exact decodes done so far (a benchmark and test figure)
        self.regression = generator.shape.vertex_regression  # None: the shape model, linearised

    def reset(self) -> None:
        """Forget the anchor and the feedback offset (e.g. after the shape model changed)."""
        self._anchor = None
        self._offset = None
        self.owner = None

    def seed(self, given: dict | None, vertices: np.ndarray | None, owner=None) -> None:
        """Carry a body made elsewhere for ``given`` (Generate's, Update Body's; (13380, 3) metres on
        the floor) into the next bodies, as :meth:`settled` carries its own: its offset from the
        preview's own body there.  None: no offset.  ``owner`` names whose body it is.

        Without it the first change after Generate fell back onto the shape-model body (up to
        ~20 mm at a vertex for +1 mm of stature) and snapped back once at rest."""
        self.owner = owner
        self._offset = None if vertices is None else np.asarray(vertices, np.float64) - self._plain(given)[0]

    def _decode(self, pred) -> np.ndarray:
        self.exact_decodes += 1
        return self.generator.body_from_values(np.array([pred.values[k] for k in KEYS]))

    def exact(self, given: dict):
        """(vertices, prediction) of the exact body for ``given``: the vertex regression's, or the
        shape model's, which becomes the anchor.

        Columns learned at the old anchor are kept when the given keys are the
        same: the body is smooth, and a preview never strays further than
        TRUST from its anchor.
        """
        pred = self.generator.predict(given)
        if self.regression is not None:
            return self._regression_body(pred), pred
        return self._re_anchor(pred, _given_of(pred)), pred

    def _regression_body(self, pred) -> np.ndarray:
        from .generate import place_on_floor

        return place_on_floor(self.regression.body(np.array([pred.values[k] for k in KEYS])))

    def _re_anchor(self, pred, given: dict) -> np.ndarray:
        x = self._decode(pred)
        old = self._anchor
        columns = old.columns if old is not None and old.given.keys() == given.keys() else {}
        self._anchor = _Anchor(given, x, columns)
        return x

    def settled(self, given: dict, owner=None):
        """The body at rest for ``given``: a :class:`.generate.GeneratedBody`, unrefined
        (``Generator.generate(given, refine=False)``; its ``measured`` values are that body's).  Its
        offset from the preview's own body is added to the next bodies (:meth:`body`); ``owner`` as
        in :meth:`seed`."""
        body = self.generator.generate(given, refine=False)
        self.seed(given, body.vertices, owner)
        return body

    def body(self, given: dict):
        """(vertices, prediction, exact) for ``given`` ({key: mm, weight: kg}), a preview where it can.

        exact: the body is the model's own for it (the vertex regression's, or the shape model
        decoded), not a linearisation.  After a :meth:`settled` body, that body's feedback offset
        is added."""
        x, pred, exact = self._plain(given)
        if self._offset is not None:
            x = x + self._offset
            x[:, 2] -= x[:, 2].min()
        return x, pred, exact

    def _plain(self, given: dict):
        """:meth:`body` without the feedback offset: the regression's body, or the shape-model body
        (a preview where it can)."""
        pred = self.generator.predict(given)
        if self.regression is not None:
            return self._regression_body(pred), pred, True
        given = _given_of(pred)
        a = self._anchor
        if a is None or a.given.keys() != given.keys():
            return self._re_anchor(pred, given), pred, True
        step = {k: given[k] - a.given[k] for k in given if given[k] != a.given[k]}
        unknown = [k for k in step if k not in a.columns]
        if any(abs(d) > TRUST[UNIT[k]] for k, d in step.items()) or len(unknown) > 1:
            return self._re_anchor(pred, given), pred, True
        if unknown:
            # the first change of this key: decode exactly and learn its column from it
            k = unknown[0]
            x = self._decode(pred)
            known = a.vertices + sum((a.columns[j] * d for j, d in step.items() if j != k), np.zeros_like(x))
            a.columns[k] = (x - known) / step[k]
            return x, pred, True
        x = a.vertices + sum((a.columns[k] * d for k, d in step.items()), np.zeros_like(a.vertices))
        x[:, 2] -= x[:, 2].min()  # the anchor and the columns are on the floor; keep the sum there exactly
        return x, pred, not step


def _given_of(pred) -> dict:
    """{key: value} of a prediction's given (input) keys, as validated."""
    return {k: float(pred.values[k]) for k, s in pred.source.items() if s == "input"}
