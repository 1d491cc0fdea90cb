"""Train one sex's block shape model: from a folder of meshes, or from a synthetic population.

Pipeline (both entry points): measure every training body (26 measurements),
encode it (:mod:`.encoding`), fit the per-region PCA + selected regressions
(:mod:`.shape_model`), and embed a measurement model (:mod:`.recovery`) fitted
on a survey table (``measurements_csv``) or on the training bodies' own
measurements.

* :func:`train_from_meshes`: OBJ/PLY meshes in the template topology, with
  ``progress(fraction, message)`` and ``cancel() -> bool`` callbacks (the
  Blender Training sub-panel runs it in a worker thread).
* :func:`train`: a population file of ``python -m bodysize_addon population``
  (``make model``), split 90/10 with a seed; the 10 % are held out.

Neither saves: the caller writes ``model.save(tmp); tmp.replace(out)``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .errors import BodysizeError, Cancelled
from .keys import KEYS, check_sex

TEST_FRACTION = 0.1
CHUNK = 60  # bodies per worker task: a few seconds of work, ~10 MB of vertices to send
MIN_MESHES = 10  # fewer cannot support a per-region PCA; a useful model needs hundreds
# fewer training bodies get no vertex regression: its 27 coefficients per coordinate would be fitted
# to hardly more bodies than that (30 meshes leave 3 degrees of freedom), and its body is a guess
REGRESSION_MIN_BODIES = 100
POPULATION_ARRAYS = ("vertices", "sex", "seed")


def measure_all(vertices: np.ndarray, progress=None, workers: int = 1) -> np.ndarray:
    """(n, 13380, 3) bodies -> (n, 26) mm in KEYS order; ``workers`` > 1: that many processes."""
    if workers > 1:
        parts = _in_processes(_measure_chunk, vertices, workers, progress, "measured")
        return np.concatenate(parts) if parts else np.empty((0, len(KEYS)))
    from .measure import measure

    out = np.empty((len(vertices), len(KEYS)))
    for i, v in enumerate(vertices):
        m = measure(v)
        out[i] = [m[k] for k in KEYS]
        if progress and (i + 1) % 200 == 0:
            progress(f"measured {i + 1}/{len(vertices)} bodies")
    return out


def encode_all(vertices: np.ndarray, progress=None, workers: int = 1) -> np.ndarray:
    """(n, 13380, 3) bodies -> (n, 26756, 15) float32 codes (:func:`.encoding.encode_many`) in ``workers`` processes."""
    from .encoding import encode_many

    if workers <= 1:
        return encode_many(vertices)
    return np.concatenate(_in_processes(_encode_chunk, vertices, workers, progress, "encoded"))


def _measure_chunk(vertices: np.ndarray) -> np.ndarray:
    return measure_all(vertices)


def _encode_chunk(vertices: np.ndarray) -> np.ndarray:
    from .encoding import encode_many

    return encode_many(vertices)


def _in_processes(fn, vertices: np.ndarray, workers: int, progress, verb: str) -> list:
    """[fn(chunk)] over chunks of ``vertices`` in order, computed by ``workers`` processes."""
    from .parallel import in_processes

    n = len(vertices)
    step = max(1, min(CHUNK, -(-n // workers)))
    starts = range(0, n, step)
    out = [None] * len(starts)
    done = 0
    for j, part in in_processes(fn, [(vertices[s : s + step],) for s in starts], workers):
        out[j] = part
        done += len(part)
        if progress:
            progress(f"{verb} {done}/{n} bodies")
    return out


def region_triangles() -> list[tuple[str, np.ndarray]]:
    """[(region name, (t,) triangle indices)] of the 16 regions."""
    from .regions import load_regions, triangle_membership
    from .template import load_template

    regions = load_regions()
    member = triangle_membership(load_template())
    return [(name, np.flatnonzero(member[:, i])) for i, name in enumerate(regions.names)]


def read_population(path) -> tuple[np.ndarray, str, int]:
    """(vertices (n, 13380, 3) float32 metres, sex, seed) of a population file (plain npz read)."""
    from .assets import load_npz
    from .template import N_VERTICES

    z = load_npz(path, "population file", required=POPULATION_ARRAYS)
    v = z["vertices"]
    if v.ndim != 3 or v.shape[1:] != (N_VERTICES, 3) or len(v) == 0:
        raise BodysizeError(f"{path}: vertices have shape {v.shape}, expected (N, {N_VERTICES}, 3)")
    return v, check_sex(str(z["sex"])), int(z["seed"])


def train_from_meshes(
    sex: str, mesh_paths, measurements_csv=None, *, progress=None, cancel=None, trained_in: str = "blender"
):
    """Train a ShapeModel (not saved) from meshes in the template topology.

    mesh_paths: at least ``MIN_MESHES`` OBJ/PLY files (vertices in metres);
    measurements_csv: optional ANSUR II-style survey for the embedded
    measurement model (else the meshes' own measurements, or ANSUR II's
    statistics when there are fewer than 28 meshes).  progress(fraction 0..1,
    message) is called between steps; cancel() -> True there raises
    :class:`.errors.Cancelled`.  ``meta`` records the meshes' folder, their
    number, the measurement model, the time and ``trained_in``.
    """
    from .ansur import read_survey_csv
    from .encoding import encode_many
    from .measure import measure
    from .meshio import read_mesh
    from .recovery import MeasurementModel, load_measurement_model
    from .shape_model import train_shape_model
    from .template import N_VERTICES

    check_sex(sex)

    def say(fraction: float, message: str) -> None:
        if progress is not None:
            progress(fraction, message)
        if cancel is not None and cancel():
            raise Cancelled("training cancelled")

    t0 = time.perf_counter()
    files = [Path(p) for p in mesh_paths]
    n = len(files)
    if n < MIN_MESHES:
        raise BodysizeError(f"{n} meshes are too few to train: need at least {MIN_MESHES}")
    folder = files[0].parent.name
    rows = None
    if measurements_csv:  # read first: a bad CSV should fail before minutes of work
        say(0.0, f"reading {Path(measurements_csv).name}")
        rows = read_survey_csv(measurements_csv)
    vertices = np.empty((n, N_VERTICES, 3), dtype=np.float64)
    measurements = np.empty((n, len(KEYS)))
    for i, f in enumerate(files):
        say(0.4 * i / n, f"measuring {f.name} ({i + 1}/{n})")
        vertices[i] = read_mesh(f)
        m = measure(vertices[i])
        measurements[i] = [m[k] for k in KEYS]
    say(0.4, f"encoding {n} meshes")
    codes = encode_many(vertices)
    regression = _vertex_regression(sex, measurements, vertices, align=True)
    del vertices
    regions = region_triangles()
    done = [0]

    def region_progress(msg):
        done[0] += 1
        say(0.5 + 0.45 * done[0] / len(regions), msg.split(":")[0])

    say(0.5, "fitting regions")
    model = train_shape_model(sex, codes, measurements, regions, progress=region_progress)
    del codes
    model.vertex_regression = regression
    if rows is not None:
        mm = MeasurementModel.fit(rows, label=f"survey {Path(measurements_csv).name}")
    elif n >= len(KEYS) + 2:
        mm = MeasurementModel.fit(measurements, label=f"meshes {folder}")
    else:
        # too few meshes for a 26 x 26 covariance: embed the ANSUR II statistics instead
        mm = load_measurement_model(sex, "ansur")
    model.measurement_arrays = mm.to_arrays(prefix="mm_")
    model.meta = {
        "meshes": folder,
        "n_train": n,
        "measurement_model": mm.label,
        "train_seconds": round(time.perf_counter() - t0, 1),
        "trained_in": trained_in,
    }
    say(0.95, "span Jacobian (52 decodes)")
    _with_jacobian(model)
    say(0.97, "trained")
    return model


def train(sex: str, population_path, measurements_csv=None, seed: int = 0, progress=None, workers: int = 1):
    """Train and return a ShapeModel (not saved) from a population file; progress(message).

    workers: processes that measure and encode the bodies (the slow part); the
    model does not depend on it.
    """
    from .ansur import read_survey_csv, split_indices
    from .recovery import MeasurementModel
    from .shape_model import train_shape_model

    check_sex(sex)
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    survey = None
    if measurements_csv:  # read first: a bad CSV should fail before minutes of work
        survey = MeasurementModel.fit(read_survey_csv(measurements_csv), label=f"survey {Path(measurements_csv).name}")
    vertices, pop_sex, pop_seed = read_population(population_path)
    if pop_sex != sex:
        raise BodysizeError(f"{population_path}: population is {pop_sex}, but --sex {sex} was asked")
    if len(vertices) < 20:
        raise BodysizeError(f"{population_path}: {len(vertices)} bodies are too few to train (need >= 20)")
    train_idx, test_idx = split_indices(len(vertices), seed=seed, test_fraction=TEST_FRACTION)
    say(f"population {population_path}: {len(vertices)} {sex} bodies, {len(train_idx)} train / {len(test_idx)} test")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BodysizeError(f"workers must be a positive integer, got {workers!r}")
    measurements = measure_all(vertices[train_idx], progress=say, workers=workers)
    say(f"measured in {time.perf_counter() - t0:.1f} s")
    codes = encode_all(vertices[train_idx], progress=say, workers=workers)
    say(f"encoded in {time.perf_counter() - t0:.1f} s")
    model = train_shape_model(sex, codes, measurements, region_triangles(), progress=say, seed=seed)
    del codes
    model.vertex_regression = _vertex_regression(sex, measurements, vertices[train_idx])
    mm = survey or MeasurementModel.fit(measurements, label=f"population {Path(population_path).name}")
    model.measurement_arrays = mm.to_arrays(prefix="mm_")
    model.meta = {
        "population": Path(population_path).name,
        "population_seed": int(pop_seed),
        "n_population": len(vertices),
        "n_train": int(len(train_idx)),
        "split_seed": int(seed),
        "test_fraction": TEST_FRACTION,
        "measurement_model": mm.label,
        "train_seconds": round(time.perf_counter() - t0, 1),
        "components": {r.name: int(len(r.explained)) for r in model.regions},
    }
    say("span Jacobian (52 decodes)")
    _with_jacobian(model)
    say(f"trained in {time.perf_counter() - t0:.1f} s")
    return model


def _vertex_regression(sex: str, measurements: np.ndarray, vertices: np.ndarray, align: bool = False):
    """The :class:`.vertex_regression.VertexRegression` of training bodies (n, 13380, 3) metres with
    their measurements (n, 26) mm, each body placed on the floor as generated bodies are; None for
    fewer than ``REGRESSION_MIN_BODIES`` bodies (the unrefined path then decodes).  ``align``: turn
    each body onto the template about Z first (meshes a user trains on may face anywhere; the
    block model's codes do not see a turn, a map to vertices does); a population is made in the
    template's frame.

    It does not take this sex's ``generate.NO_FEEDBACK`` keys, as the feedback does not pull them:
    no training man has ANSUR's chest breadth at his chest girth, and taking it the map narrowed
    the chest, missing held-out men's chest girth by 22.0 mm on average (7.2 mm without it; the
    first 150 held-out men: the unrefined body 0.68 x the time, the other 25 keys the same, the
    chest breadth 27.5 -> 38.2 mm off)."""
    from .generate import NO_FEEDBACK, place_on_floor
    from .vertex_regression import VertexRegression

    if len(measurements) < REGRESSION_MIN_BODIES:
        return None
    if align:
        from .definitions import get_measurer

        vertices = [get_measurer().align(np.asarray(v, dtype=np.float64))[0] for v in vertices]
    placed = np.stack([place_on_floor(v) for v in vertices])
    return VertexRegression.fit(measurements, placed, ignored=NO_FEEDBACK[sex])


def _with_jacobian(model) -> None:
    """Give a trained model its span Jacobian (:func:`.calibration.span_jacobian`, ~2 s), so that
    its file carries it and an unrefined body's feedback costs nothing to set up.  A decoder of its
    own: the Blender Training sub-panel trains in a worker thread, and decoders are not thread-safe."""
    from .calibration import span_jacobian
    from .decoding import Decoder

    model.jacobian = span_jacobian(model, Decoder())
