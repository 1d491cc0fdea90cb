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
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .errors import BodysizeError
from .keys import KEYS, SEXES, check_sex, check_values

GIVEN_WEIGHT = 1.0
PREDICTED_WEIGHT = 0.5
PREDICTED_TOLERANCE_MM = 15.0
REFINE_TOLERANCE_MM = 1.0  # a key this close to its target (or its band) needs no further pass
PREDICTED_OVERSHOOT_MM = 5.0  # a predicted key this far outside its band is worth another pass
EXTRA_REFINE_PASSES = 2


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
        """Validated given values -> recovery.Prediction of all 26."""
        return self.measurements.predict(check_values(given), method=self.method)

    def body_from_values(self, values: np.ndarray) -> np.ndarray:
        """(26,) mm in KEYS order -> (13380, 3) vertices on the floor, unrefined."""
        return place_on_floor(self.decoder.decode(self.shape.code(values)))

    def generate(self, given: dict, refine: bool = True) -> GeneratedBody:
        from .measure import measure

        timings = {}
        t0 = time.perf_counter()
        pred = self.predict(given)
        t1 = time.perf_counter()
        timings["predict"] = t1 - t0
        values = np.array([pred.values[k] for k in KEYS])
        code = self.shape.code(values)
        t2 = time.perf_counter()
        timings["shape_code"] = t2 - t1
        vertices = place_on_floor(self.decoder.decode(code))
        t3 = time.perf_counter()
        timings["decode"] = t3 - t2
        measured = measure(vertices)
        refined = {k: False for k in KEYS}
        if refine:
            from .refine import refine as refine_body

            # Given keys are pulled onto their targets; predicted ones (weight 0.5) only back
            # inside +-15 mm of theirs, also when refining the others makes them drift.
            weights = {k: GIVEN_WEIGHT if pred.source[k] == "input" else PREDICTED_WEIGHT for k in KEYS}
            slack = {k: 0.0 if pred.source[k] == "input" else PREDICTED_TOLERANCE_MM for k in KEYS}
            # A measurement that takes a maximum or a most-posterior point can switch to another
            # level as the body changes; then the tapes located on the refined body disagree with
            # the ones refinement held fixed.  Refining again from the refined body (tapes
            # re-located there) settles it: a second pass is rare and a third rarer still.
            for _ in range(1 + EXTRA_REFINE_PASSES):
                miss = [
                    k
                    for k in KEYS
                    if abs(measured[k] - pred.values[k])
                    > slack[k] + (REFINE_TOLERANCE_MM if pred.source[k] == "input" else PREDICTED_OVERSHOOT_MM)
                ]
                if not miss:
                    break
                vertices = place_on_floor(refine_body(vertices, dict(pred.values), weights, slack=slack))
                measured = measure(vertices)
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
        return GeneratedBody(
            vertices, dict(pred.values), dict(pred.sd), dict(pred.source), measured, refined, pl, timings, warnings
        )


def read_measurement_set(path) -> tuple[dict, str | None]:
    """({key: mm} inputs, sex or None) from a measurement JSON file.

    Accepts {key: number} or predict's {key: {"value": mm, "source": ...}}
    (only "input" entries are inputs), with an optional "sex"; a
    "plausibility" entry is ignored.  Values are validated by the caller.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BodysizeError(f"{path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BodysizeError(f"{path}: not valid JSON ({exc.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise BodysizeError(f"{path}: expected a JSON object of measurement: millimetres")
    sex = data.pop("sex", None)
    if sex is not None and sex not in SEXES:
        raise BodysizeError(f"{path}: unknown sex {sex!r}: expected 'female' or 'male'")
    out = {}
    for k, v in data.items():
        if k == "plausibility":
            continue
        if isinstance(v, dict):
            if v.get("source", "input") != "input":
                continue  # predicted values in a predict output are not inputs
            v = v.get("value")
        out[k] = v
    return out, sex
