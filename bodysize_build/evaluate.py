"""``evaluate``: the paper's tables on held-out bodies, written to ``docs/results.md``.

For each sex the default shape model (``assets/models/{sex}.npz``) is tested on
the population's held-out 10 % (same seeded split as training):

* **Table 1** — all 26 measurements given: absolute error of the 26
  measurements of the generated bodies (mean, SD, max, min in mm; mean relative
  error in %), for the block method with and without refinement and for the
  two baselines (:mod:`.baselines`).
* **Table 2** — relative Hausdorff error H(X_gen, X_test) / bounding-box
  diagonal of X_test (symmetric Hausdorff distance between the two vertex sets,
  after rigid alignment), mean and max in %, and the mean per-vertex
  distance (same topology) in mm.
* **Figure 4** — mean absolute error of the non-given measurements against the
  number given (1-10, random choices, 100 trials each) for Algorithm 2, linear
  regression and the conditional Gaussian, on the population test split and on
  ANSUR II's held-out 10 %.

``--quick`` uses fewer test bodies, baseline training bodies and trials: a smoke
run whose numbers are not the published ones.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from bodysize_addon.keys import KEYS, SEXES

DOCS = Path(__file__).resolve().parent.parent / "docs"
BUILD = Path(__file__).resolve().parent.parent / "build"


def population_for(model, sex: str, progress):
    """The model's training population: ``build/population_{sex}.npz`` or re-synthesised from its seed."""
    from .population import load_population, save_population, synthesise

    path = BUILD / model.meta.get("population", f"population_{sex}.npz")
    if path.is_file():
        pop = load_population(path)
        if pop.seed == model.meta.get("population_seed") and len(pop) == model.meta.get("n_population"):
            return pop
    progress(f"re-synthesising the {sex} population (seed {model.meta['population_seed']})")
    pop = synthesise(sex, int(model.meta["n_population"]), int(model.meta["population_seed"]))
    save_population(pop, path)
    return pop


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance (metres) between two (n, 3) point sets."""
    return max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max())


def shape_errors(gen: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """(relative Hausdorff in %, mean per-vertex distance in mm) of one generated body.

    The generated body is first rigidly aligned to the reference (Kabsch), as
    for the round-trip checks: a body's orientation is not part of its shape.
    """
    from bodysize_addon.encoding import rigid_align

    gen = rigid_align(gen, ref)
    diag = np.linalg.norm(ref.max(axis=0) - ref.min(axis=0))
    return 100 * hausdorff(gen, ref) / diag, 1000 * np.linalg.norm(gen - ref, axis=1).mean()


def _row(name, err, rel, haus, pv):
    return {
        "method": name,
        "mean": float(err.mean()),
        "sd": float(err.std()),
        "max": float(err.max()),
        "min": float(err.min()),
        "rel": float(rel.mean()),
        "per_key_max": float(err.max(axis=0).max()),
        "haus_mean": float(np.mean(haus)),
        "haus_max": float(np.max(haus)),
        "vertex_mean": float(np.mean(pv)),
        "given_within_2mm": float((err <= 2.0).mean()),
    }


def evaluate_sex(sex: str, quick: bool, progress) -> dict:
    from bodysize_addon.ansur import split_indices
    from bodysize_addon.assets import default_model_path
    from bodysize_addon.encoding import encode_many
    from bodysize_addon.generate import Generator, place_on_floor, shared_decoder
    from bodysize_addon.measure import measure
    from bodysize_addon.shape_model import ShapeModel
    from bodysize_addon.training import measure_all

    from .baselines import GlobalGP, GlobalLinear

    model = ShapeModel.load(default_model_path(sex))
    pop = population_for(model, sex, progress)
    train_idx, test_idx = split_indices(
        len(pop), seed=int(model.meta["split_seed"]), test_fraction=float(model.meta["test_fraction"])
    )
    if quick:
        test_idx = test_idx[:12]
    n_base = 250 if quick else len(train_idx)
    V_test = pop.vertices[test_idx].astype(np.float64)
    M_test = measure_all(V_test)
    gen = Generator(sex, model, measurement_model="population")
    decoder = shared_decoder()

    progress(f"{sex}: baselines on {n_base} training bodies")
    t0 = time.perf_counter()
    base_idx = train_idx[:n_base]
    codes = encode_many(pop.vertices[base_idx])
    M_base = measure_all(pop.vertices[base_idx])
    baselines = [GlobalLinear(codes, M_base), GlobalGP(codes, M_base, max_train=400 if quick else 1200)]
    del codes
    progress(f"{sex}: baselines trained in {time.perf_counter() - t0:.0f} s")

    # "block, no refinement" is the paper's row (one decode of the regression's code, like the
    # baselines); "+ feedback" adds the measurement feedback to it (the no-refinement default until
    # 2026-12-18, which now grows from the vertex regression's body).  "refined (default)" starts
    # from the decoded body and refines the feedback body too where a given value is still missed;
    # "block, refined" from the decoded body alone (no second start).
    methods = {
        "refined (default)": [],
        "block, refined (from the decoded body)": [],
        "vertex regression + feedback (--no-refine default)": [],
        "block, no refinement + feedback": [],
        "vertex regression alone": [],
        "block, no refinement": [],
    }
    methods.update({b.name: [] for b in baselines})
    shapes = {name: [] for name in methods}
    timings, timings_fed = [], []
    for i, (v_ref, m_ref) in enumerate(zip(V_test, M_test)):
        given = dict(zip(KEYS, m_ref))
        ref = place_on_floor(v_ref)
        body = gen.generate(given, refine=True)
        timings.append(body.timings["total"])
        block = gen.generate(given, refine=True, calibrate=False)
        unrefined = gen.generate(given, refine=False)  # (not `quick`: that is the --quick flag)
        timings_fed.append(unrefined.timings["total"])
        fed = gen.generate(given, refine=False, calibrate=True)
        plain = gen.body_from_values(m_ref)
        outs = {
            "refined (default)": body.vertices,
            "block, refined (from the decoded body)": block.vertices,
            "vertex regression + feedback (--no-refine default)": unrefined.vertices,
            "block, no refinement + feedback": fed.vertices,
            "vertex regression alone": place_on_floor(gen.shape.vertex_regression.body(m_ref)),
            "block, no refinement": plain,
        }
        for b in baselines:
            outs[b.name] = place_on_floor(decoder.decode(b.code(m_ref)))
        for name, v in outs.items():
            m = measure(v)
            methods[name].append([m[k] for k in KEYS])
            shapes[name].append(shape_errors(v, ref))
        if (i + 1) % 10 == 0:
            progress(f"{sex}: {i + 1}/{len(V_test)} test bodies")

    rows = []
    for name in methods:
        got = np.array(methods[name])
        err = np.abs(got - M_test)
        rel = 100 * err / M_test
        haus = [s[0] for s in shapes[name]]
        pv = [s[1] for s in shapes[name]]
        rows.append(_row(name, err, rel, haus, pv))
    refined_err = np.abs(np.array(methods["refined (default)"]) - M_test)
    per_key = {k: float(refined_err[:, j].mean()) for j, k in enumerate(KEYS)}
    per_key_max = {k: float(refined_err[:, j].max()) for j, k in enumerate(KEYS)}

    # Figure 4, population split: fit on the training bodies' measurements.
    from .recovery_eval import evaluate_recovery

    trials = 20 if quick else 100
    M_train = M_base if quick else measure_all(pop.vertices[train_idx])
    fig_pop = evaluate_recovery(M_train, M_test, n_given=range(1, 11), trials=trials, seed=0)
    from bodysize_addon.ansur import holdout_split, read_ansur

    rows_a = read_ansur(sex)
    tr, te = holdout_split(sex)
    fig_ansur = evaluate_recovery(rows_a[tr], rows_a[te], n_given=range(1, 11), trials=trials, seed=0)
    regions = [
        {
            "name": r.name,
            "triangles": int(len(r.triangles)),
            "components": int(len(r.explained)),
            "explained": float(r.explained.sum()),
            "rank": int(r.basis.shape[0]),
            "kept": [k for k, keep in zip(KEYS, r.kept) if keep],
        }
        for r in model.regions
    ]
    return {
        "regions": regions,
        "model_mb": default_model_path(sex).stat().st_size / 1e6,
        "sex": sex,
        "n_test": int(len(test_idx)),
        "n_train": int(len(train_idx)),
        "n_baseline_train": int(n_base),
        "table1": rows,
        "per_key_mean": per_key,
        "per_key_max": per_key_max,
        "generate_ms_median": 1000 * float(np.median(timings)),
        "generate_fed_ms_median": 1000 * float(np.median(timings_fed)),
        "figure4": {
            "population": {f"{m}:{k}": v for (m, k), v in fig_pop.items()},
            "ansur": {f"{m}:{k}": v for (m, k), v in fig_ansur.items()},
        },
        "trials": trials,
    }


PAPER = {"mean": 1.78, "max": 5.18, "haus": 4.05}


def write_markdown(results: list[dict], path: Path, command: str) -> None:
    lines = [
        "# Results: the block method on held-out bodies",
        "",
        f"Produced by `{command}` ({time.strftime('%Y-%m-%d')}). Held-out bodies: the population's 10 % test split"
        " (seeded, never seen in training). Bodies are generated from all 26 measured values of each test body.",
        "The paper (Gao, Jiang & Shi 2017) reports 1.78 mm mean / 5.18 mm max error on the 26 measurements and"
        " 4.05 % relative Hausdorff error (baselines 7.23 % and 5.49 %).",
        "",
    ]
    for r in results:
        lines += [
            f"## {r['sex']} ({r['n_test']} test bodies; block model trained on {r['n_train']},"
            f" baselines on {r['n_baseline_train']})",
            "",
            "**Table 1** — absolute error of the 26 measurements of the generated bodies (mm):",
            "",
            "| method | mean | SD | max | min | mean relative % | within 2 mm |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for row in r["table1"]:
            lines.append(
                f"| {row['method']} | {row['mean']:.2f} | {row['sd']:.2f} | {row['max']:.2f} |"
                f" {row['min']:.3f} | {row['rel']:.3f} | {100 * row['given_within_2mm']:.1f} % |"
            )
        lines += [
            "",
            "**Table 2** — shape error against the test body:",
            "",
            "| method | relative Hausdorff mean % | max % | mean vertex distance mm |",
            "|---|---:|---:|---:|",
        ]
        for row in r["table1"]:
            lines.append(
                f"| {row['method']} | {row['haus_mean']:.2f} | {row['haus_max']:.2f} | {row['vertex_mean']:.1f} |"
            )
        lines += [
            "",
            "Per-measurement mean / max absolute error with refinement (mm):",
            "",
            "| key | mean | max |",
            "|---|---:|---:|",
        ]
        for k in KEYS:
            lines.append(f"| {k} | {r['per_key_mean'][k]:.2f} | {r['per_key_max'][k]:.2f} |")
        lines += [
            "",
            f"Median generate time with refinement: {r['generate_ms_median']:.0f} ms; without refinement"
            " (the vertex regression with the span feedback, the default):"
            f" {r.get('generate_fed_ms_median', float('nan')):.0f} ms.",
            "",
            f"Block model ({r['model_mb']:.1f} MB): per region the PCA components kept (explained variance"
            " 99.95 %, at most 120), the rank of the stored map, and the measurements the regression keeps"
            " (group lasso, 1-SE rule; see docs/method.md):",
            "",
            "| region | triangles | components | explained | rank | kept | dropped |",
            "|---|---:|---:|---:|---:|---:|---|",
        ]
        for g in r["regions"]:
            dropped = [k for k in KEYS if k not in g["kept"]]
            lines.append(
                f"| {g['name']} | {g['triangles']} | {g['components']} | {100 * g['explained']:.2f} % |"
                f" {g['rank']} | {len(g['kept'])} | {', '.join(dropped) or '—'} |"
            )
        lines += [
            "",
            f"**Figure 4** — mean absolute error (mm) of the non-given measurements, {r['trials']} random"
            " choices per count (`docs/img/figure4_" + r["sex"] + ".png`):",
            "",
        ]
        head = "| data | method | " + " | ".join(str(k) for k in range(1, 11)) + " |"
        lines += [head, "|---|---|" + "---:|" * 10]
        for data in ("population", "ansur"):
            for m in ("algorithm2", "linear", "gaussian", "mean"):
                vals = [r["figure4"][data][f"{m}:{k}"] for k in range(1, 11)]
                lines.append(f"| {data} | {m} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
        lines.append("")
    # what other commands and people wrote below these tables stays, from the real-people
    # section's marker on (bodysize_build.real_people evaluate --write-docs, its reading notes,
    # the sweep line, then the weight section of scripts/weight_report.py)
    old = path.read_text(encoding="utf-8") if path.is_file() else ""
    start = old.find("<!-- real-people:begin -->")
    if start < 0:
        start = old.find("<!-- weight_report:start")
    kept = [old[start:].rstrip("\n")] if start >= 0 else []
    path.write_text("\n".join(lines + [s for k in kept for s in ("", k)]) + "\n", encoding="utf-8")


def plot_figure4(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    names = {
        "algorithm2": "Algorithm 2 (paper)",
        "linear": "linear regression",
        "gaussian": "conditional Gaussian",
        "mean": "mean only",
    }
    for ax, data in zip(axes, ("population", "ansur")):
        for m, style in zip(names, ("o-", "s--", "^-", ":")):
            ax.plot(range(1, 11), [result["figure4"][data][f"{m}:{k}"] for k in range(1, 11)], style, label=names[m])
        ax.set_title(
            f"{result['sex']}: {'population test split' if data == 'population' else 'ANSUR II held-out 10 %'}"
        )
        ax.set_xlabel("number of given measurements")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean absolute error of the others (mm)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(quick: bool = False, out_dir: Path = DOCS, sexes=SEXES) -> list[dict]:
    def progress(msg):
        print(msg, file=sys.stderr, flush=True)

    results = [evaluate_sex(sex, quick, progress) for sex in sexes]
    out_dir = Path(out_dir)
    (out_dir / "img").mkdir(parents=True, exist_ok=True)
    command = "python -m bodysize_addon evaluate" + (" --quick" if quick else "")
    (out_dir / "results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    write_markdown(results, out_dir / "results.md", command)
    for r in results:
        plot_figure4(r, out_dir / "img" / f"figure4_{r['sex']}.png")
    return results


def run_cli(args) -> int:
    """``evaluate`` (see the module docstring)."""
    run(quick=args.quick, out_dir=Path(args.out_dir), sexes=args.sex or SEXES)
    print(f"wrote {Path(args.out_dir) / 'results.md'}", file=sys.stderr)
    return 0
