"""Make a body from measurements: predict the missing ones, decode, refine.

:class:`Generator` holds everything that is expensive to set up (the shape
model, the measurement model, the decoder's factorisations) so that each
:meth:`Generator.generate` call is cheap.  Steps:

1. validate the given values (:func:`.keys.check_values`) and predict the other
   measurements with their SDs (:mod:`.recovery`);
2. the block shape model maps all 26 to a blended deformation code
   (:mod:`.shape_model`), decoded into vertices (:mod:`.decoding`);
3. feet on the floor (min z = 0), centred at x = y = 0;
4. optional refinement (:mod:`.refine`) towards the targets: given values with
   weight 1.0, predicted ones with weight 0.5 and only when missed by > 15 mm.

Any input that passes validation (:func:`.keys.check_values` and the joint rules
of :func:`.inputs.check_consistent`) yields a body: a decoded body that is
degenerate (lying, upside down, a tape section missing) is replaced by one
decoded nearer the population and scaled (:meth:`Generator.decode_safely`), and
refinement keeps the best iterate.  A given value missed by more than
``MISS_WARNING_MM`` is named in ``GeneratedBody.warnings``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .errors import BodysizeError
from .keys import KEYS, check_sex, check_values

GIVEN_WEIGHT = 1.0
PREDICTED_WEIGHT = 0.5
PREDICTED_TOLERANCE_MM = 15.0
REFINE_TOLERANCE_MM = 1.0  # a key this close to its target (or its band) needs no further pass
PREDICTED_OVERSHOOT_MM = 5.0  # a predicted key this far outside its band is worth another pass
EXTRA_REFINE_PASSES = 2
GIVEN_ONLY_PREDICTED_WEIGHT = 0.02  # predicted keys' weight in the last pass for missed given keys
MISS_WARNING_MM = 2.0  # a given value missed by more than this is named in the warnings
FALLBACK_BLENDS = (0.5, 0.0)  # shares of the (scaled) targets' distance from the mean tried after a failed decode


@lru_cache(maxsize=1)
def shared_decoder():
    """One Decoder per process: its set-up (two factorisations) is the expensive part."""
    from .decoding import Decoder

    return Decoder()


@dataclass
class GeneratedBody:
    """Result of :meth:`Generator.generate`.

    vertices: (13380, 3) float64 metres, feet at z = 0; targets/sd: {key: mm};
    source: {key: "input"|"predicted"}; measured: {key: mm} on the result;
    refined: {key: bool} whether refinement pulled the key (every given key; a
    predicted one only when the body missed it by more than 15 mm);
    plausibility: recovery.Plausibility; timings: {step: seconds}.
    """

    vertices: np.ndarray
    targets: dict
    sd: dict
    source: dict
    measured: dict
    refined: dict
    plausibility: object
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    def misses(self, tolerance_mm: float = MISS_WARNING_MM) -> dict[str, float]:
        """{key: measured - target mm} of the given keys missed by more than ``tolerance_mm``."""
        return {
            k: self.measured[k] - self.targets[k]
            for k in KEYS
            if self.source[k] == "input" and abs(self.measured[k] - self.targets[k]) > tolerance_mm
        }

    def report(self) -> dict:
        """JSON-ready report: per key target, source, sd, measured, error; timings."""
        pl = self.plausibility
        return {
            "measurements": {
                k: {
                    "target": round(self.targets[k], 2),
                    "source": self.source[k],
                    "sd": round(self.sd[k], 2),
                    "measured": round(self.measured[k], 2),
                    "error": round(self.measured[k] - self.targets[k], 2),
                    "refined": bool(self.refined.get(k, False)),
                }
                for k in KEYS
            },
            "plausibility": {"d2": pl.d2, "dof": pl.dof, "p": pl.p, "label": pl.label},
            "timings_ms": {k: round(v * 1000, 2) for k, v in self.timings.items()},
            "warnings": list(self.warnings),
        }


def place_on_floor(vertices: np.ndarray) -> np.ndarray:
    """Translate (n, 3) so min z = 0 and the mean x, y is 0."""
    v = np.array(vertices, dtype=np.float64)
    v[:, 2] -= v[:, 2].min()
    v[:, :2] -= v[:, :2].mean(axis=0)
    return v


class Generator:
    """Body generator for one sex.

    shape_model: path or ShapeModel (default ``assets/models/{sex}.npz``);
    measurement_model: "ansur" (default), "population" or a path (see
    :func:`.recovery.load_measurement_model`); method: recovery method.
    """

    def __init__(self, sex: str, shape_model=None, measurement_model="ansur", method: str = "gaussian"):
        from .assets import default_model_path
        from .recovery import load_measurement_model
        from .shape_model import ShapeModel

        self.sex = check_sex(sex)
        if shape_model is None or isinstance(shape_model, (str, Path)):
            shape_model = ShapeModel.load(shape_model or default_model_path(sex))
        if shape_model.sex != sex:
            raise BodysizeError(f"shape model is for {shape_model.sex}, not {sex}")
        self.shape = shape_model
        if measurement_model == "population" and shape_model.measurement_arrays:
            from .recovery import MeasurementModel

            self.measurements = MeasurementModel.from_arrays(shape_model.measurement_arrays, prefix="mm_")
        else:
            self.measurements = load_measurement_model(sex, measurement_model)
        self.method = method
        self.decoder = shared_decoder()

    def predict(self, given: dict):
        """Validated given values -> recovery.Prediction of all 26.

        Raises BodysizeError naming the inputs when two given values conflict
        (:func:`.inputs.check_consistent`: "crotch_height 1700 is above stature 1600").
        """
        from .inputs import check_consistent

        return self.measurements.predict(check_consistent(check_values(given)), method=self.method)

    def decode_safely(self, values: np.ndarray) -> tuple[np.ndarray, dict, str]:
        """(vertices on the floor, measured {key: mm}, how) for (26,) mm targets; never degenerate.

        Far from the training population the shape model can decode a body that
        is not upright, upside down, or has a tape section missing.  Such a body
        is our own output, not bad input, so instead of raising, the targets are
        divided by the body's scale s (given stature / the model's mean), pulled
        towards the model's mean by the shares ``FALLBACK_BLENDS``, decoded, and
        the vertices multiplied by s; the last try is the mean body scaled.
        ``how`` says which: "direct", "scaled", "blend 0.5", "mean scaled".
        """
        from .measure import measure
        from .meshio import check_vertices

        def attempt(vals, scale):
            try:
                v = place_on_floor(scale * self.decoder.decode(self.shape.code(vals)))
                check_vertices(v, "decoded body", upright=False)
                m = measure(v, upright=False)
            except (BodysizeError, np.linalg.LinAlgError, FloatingPointError):
                return None
            if not all(np.isfinite(x) and x > 0 for x in m.values()):
                return None
            return v, m

        got = attempt(values, 1.0)
        if got is not None:
            return (*got, "direct")
        mean = np.asarray(self.shape.f_mean, dtype=np.float64)
        s = float(values[KEYS.index("stature")] / mean[KEYS.index("stature")])
        tries = [(values / s, "scaled")] if abs(s - 1.0) > 0.02 else []
        tries += [(mean + a * (values / s - mean), f"blend {a:g}" if a else "mean scaled") for a in FALLBACK_BLENDS]
        for vals, how in tries:
            got = attempt(vals, s)
            if got is not None:
                return (*got, how)
        raise BodysizeError("the shape model decodes no usable body, not even its mean body: the model file is broken")

    def body_from_values(self, values: np.ndarray) -> np.ndarray:
        """(26,) mm in KEYS order -> (13380, 3) vertices on the floor, unrefined."""
        return place_on_floor(self.decoder.decode(self.shape.code(values)))

    def generate(self, given: dict, refine: bool = True) -> GeneratedBody:
        timings = {}
        t0 = time.perf_counter()
        pred = self.predict(given)
        t1 = time.perf_counter()
        timings["predict"] = t1 - t0
        timings["shape_code"] = 0.0  # part of "decode" (decode_safely codes and decodes)
        values = np.array([pred.values[k] for k in KEYS])
        t2 = time.perf_counter()
        vertices, measured, how = self.decode_safely(values)
        t3 = time.perf_counter()
        timings["decode"] = t3 - t2
        refined = {k: False for k in KEYS}
        if refine:
            from .refine import objective
            from .refine import refine as refine_body

            # Given keys are pulled onto their targets; predicted ones (weight 0.5) only back
            # inside +-15 mm of theirs, also when refining the others makes them drift.
            weights = {k: GIVEN_WEIGHT if pred.source[k] == "input" else PREDICTED_WEIGHT for k in KEYS}
            slack = {k: 0.0 if pred.source[k] == "input" else PREDICTED_TOLERANCE_MM for k in KEYS}
            best = objective(measured, pred.values, weights, slack)
            # A measurement that takes a maximum or a most-posterior point can switch to another
            # level as the body changes; then the tapes located on the refined body disagree with
            # the ones refinement held fixed.  Refining again from the refined body (tapes
            # re-located there) settles it: a second pass is rare and a third rarer still.
            # refine() never returns a body further from the targets than its start, so each
            # pass keeps or improves the best body.
            for _ in range(1 + EXTRA_REFINE_PASSES):
                miss = [
                    k
                    for k in KEYS
                    if abs(measured[k] - pred.values[k])
                    > slack[k] + (REFINE_TOLERANCE_MM if pred.source[k] == "input" else PREDICTED_OVERSHOOT_MM)
                ]
                if not miss:
                    break
                info = {}
                new = refine_body(vertices, dict(pred.values), weights, slack=slack, info=info)
                new_measured = info.get("measured")
                if new_measured is None or info.get("kept_start"):
                    break  # no improvement possible from here
                score = objective(new_measured, pred.values, weights, slack)
                if score >= best:
                    break
                vertices, measured, best = place_on_floor(new), new_measured, score
            given_targets = {k: pred.values[k] for k in KEYS if pred.source[k] == "input"}
            if objective(measured, given_targets, slack={k: MISS_WARNING_MM for k in given_targets}) > 0:
                # Far from the population the many predicted targets (0.5 each) can outvote a given
                # one; a last pass with them nearly free is kept when it brings the given ones closer.
                light = {k: GIVEN_WEIGHT if k in given_targets else GIVEN_ONLY_PREDICTED_WEIGHT for k in KEYS}
                info = {}
                new = refine_body(vertices, dict(pred.values), light, slack=slack, info=info)
                if (
                    not info.get("kept_start")
                    and "measured" in info
                    and (objective(info["measured"], given_targets) < objective(measured, given_targets))
                ):
                    vertices, measured = place_on_floor(new), info["measured"]
            refined = {
                k: pred.source[k] == "input" or abs(measured[k] - pred.values[k]) >= PREDICTED_TOLERANCE_MM - 0.5
                for k in KEYS
            }
            timings["refine"] = time.perf_counter() - t3
        timings["total"] = time.perf_counter() - t0
        warnings = []
        pl = pred.plausibility
        if pl.label != "typical":
            warnings.append(
                f"{pl.label} combination of measurements (p = {pl.p:.3g}); "
                "the body extrapolates the training population"
            )
        if how != "direct":
            warnings.append(
                f"the shape model's body for these values was degenerate; started from "
                f"a body nearer the population ({how})"
            )
        body = GeneratedBody(
            vertices, dict(pred.values), dict(pred.sd), dict(pred.source), measured, refined, pl, timings, warnings
        )
        body.warnings.extend(miss_warnings(body))
        return body


def miss_warnings(body: GeneratedBody, tolerance_mm: float = MISS_WARNING_MM) -> list[str]:
    """One short line per given key missed by more than ``tolerance_mm``, e.g. for a panel's status line.

    "waist_girth missed by -47.0 mm (2200 asked, 2153.0 on the body)"; empty when every given value is hit.
    """
    return [
        f"{k} missed by {d:+.1f} mm ({body.targets[k]:g} asked, {body.measured[k]:.1f} on the body)"
        for k, d in body.misses(tolerance_mm).items()
    ]


def read_measurement_set(path) -> tuple[dict, str | None]:
    """({key: mm} validated inputs, sex or None) from a measurement JSON file.

    Accepts {key: number} or predict's {key: {"value": mm, "source": ...}}
    (only "input" entries are inputs), with an optional "sex" (any case); a
    "plausibility" entry is ignored.  Limits: :func:`.inputs.read_measurement_json`.
    """
    from .inputs import read_measurement_json

    return read_measurement_json(path)
