"""A direct linear regression from the 26 measurements to vertex positions: the quick first body.

The block shape model (:mod:`.shape_model`) regresses deformation codes and
needs a decode (~40 ms, :mod:`.decoding`) per body; the body it decodes misses
its own inputs by ~5 mm on real people (docs/results.md), so the unrefined path
then spends two or three measures on feedback.  The training bodies are
MakeHuman bodies in one pose, which MakeHuman itself makes as linear vertex
blends, so a least-squares fit ``x = x0 + B (f - mean) / sd`` over the same
training bodies and their measured values (Allen, Curless & Popović 2003 fit
such maps to scans) gives a body per input in one product (~1 ms) that misses
real people's values by 2.0 mm on average (199 held-out ANSUR II women; the
decoded body 4.8 mm) and 3.4 mm (408 men, most of it the chest breadth no body
of ours has; 5.1 mm), docs/results.md.  :meth:`.generate.Generator.generate`
without refinement starts from it and moves it onto the targets along the span
fields (:mod:`.calibration`), falling back to the decoded body where that does
not get every given value within 2 mm.  Refinement starts from the decoded
body (:meth:`.generate.Generator.generate` says why).

Stored in the shape model file under the prefix ``vr_``: ``vr_mean``,
``vr_sd`` (26,) mm, ``vr_offset`` (13380 * 3,) float32 metres (the body at the
mean input) and ``vr_slopes`` (26, 13380 * 3) float32 metres per SD (float16,
as the block model's bases are stored, would move a held-out ANSUR II man's
vertices by up to 0.5 mm: slopes reach 13 cm per SD and inputs 4.8 SD).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import BodysizeError
from .keys import KEYS
from .template import N_VERTICES

PREFIX = "vr_"


@dataclass
class VertexRegression:
    """x = offset + ((f - mean) / sd) @ slopes, reshaped to (13380, 3) metres.

    mean, sd: (26,) mm, KEYS order; offset: (40140,) float32 metres;
    slopes: (26, 40140) float32 metres per standard deviation of each input.
    """

    mean: np.ndarray
    sd: np.ndarray
    offset: np.ndarray
    slopes: np.ndarray

    def __post_init__(self):
        n = 3 * N_VERTICES
        if (
            np.shape(self.mean) != (len(KEYS),)
            or np.shape(self.sd) != (len(KEYS),)
            or np.shape(self.offset) != (n,)
            or np.shape(self.slopes) != (len(KEYS), n)
        ):
            raise BodysizeError(
                f"vertex regression has shapes {np.shape(self.mean)}, {np.shape(self.sd)}, "
                f"{np.shape(self.offset)}, {np.shape(self.slopes)}; expected (26,), (26,), ({n},), (26, {n})"
            )
        finite = all(np.all(np.isfinite(a)) for a in (self.mean, self.sd, self.offset, self.slopes))
        if not finite or np.any(np.asarray(self.sd) <= 0):
            raise BodysizeError("vertex regression has non-finite numbers or a standard deviation <= 0")

    @classmethod
    def fit(cls, measurements: np.ndarray, vertices: np.ndarray, ignored=()) -> VertexRegression:
        """Least squares over training bodies: measurements (n, 26) mm, KEYS order, of the
        bodies vertices (n, 13380, 3) metres (each placed as the caller places bodies).
        ``ignored``: keys the map does not take (their slopes are 0: the body is the training
        bodies' for the other values)."""
        f = np.asarray(measurements, dtype=np.float64)
        x = np.asarray(vertices, dtype=np.float64).reshape(len(f), -1)
        if f.ndim != 2 or f.shape[1] != len(KEYS) or len(f) <= len(KEYS) + 1:
            raise BodysizeError(f"vertex regression needs more than 27 bodies of 26 values, got {f.shape}")
        mean, sd = f.mean(axis=0), f.std(axis=0)
        if np.any(sd <= 0):
            raise BodysizeError("vertex regression: a measurement does not vary over the training bodies")
        design = np.hstack([np.ones((len(f), 1)), (f - mean) / sd])
        off = [1 + KEYS.index(k) for k in ignored]
        design[:, off] = 0.0
        coef = np.linalg.lstsq(design, x, rcond=None)[0]
        coef[off] = 0.0  # lstsq's minimum-norm answer for an all-zero column
        return cls(mean=mean, sd=sd, offset=coef[0].astype(np.float32), slopes=coef[1:].astype(np.float32))

    def body(self, values: np.ndarray) -> np.ndarray:
        """(26,) mm, KEYS order -> (13380, 3) float64 metres (not placed on the floor)."""
        z = ((np.asarray(values, dtype=np.float64) - self.mean) / self.sd).astype(np.float32)
        return (self.offset + z @ self.slopes).astype(np.float64).reshape(N_VERTICES, 3)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            PREFIX + "mean": np.asarray(self.mean, dtype=np.float64),
            PREFIX + "sd": np.asarray(self.sd, dtype=np.float64),
            PREFIX + "offset": np.asarray(self.offset, dtype=np.float32),
            PREFIX + "slopes": np.asarray(self.slopes, dtype=np.float32),
        }

    @classmethod
    def from_arrays(cls, arrays) -> VertexRegression | None:
        """From a model file's arrays; None when the file has none (trained before 2026-12-18)."""
        if PREFIX + "offset" not in arrays:
            return None
        try:
            return cls(
                mean=np.asarray(arrays[PREFIX + "mean"], dtype=np.float64),
                sd=np.asarray(arrays[PREFIX + "sd"], dtype=np.float64),
                offset=np.asarray(arrays[PREFIX + "offset"], dtype=np.float32),
                slopes=np.asarray(arrays[PREFIX + "slopes"], dtype=np.float32),
            )
        except KeyError as exc:
            raise BodysizeError(f"shape model's vertex regression is missing {exc}") from None
