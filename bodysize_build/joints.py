"""Fit the joint regressor ``assets/joint_regressor.npz`` (``python -m bodysize_addon joints --build``).

Per joint: NNLS over the ``POOL`` nearest vertices of the mean body to choose
the support, then the K largest weights refitted to sum to one, on both sexes'
training populations
rig helper vertices are fitted on the base mesh alone.
See :mod:`bodysize_addon.joints` for the method and the run-time reader.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from bodysize_addon.ansur import split_indices
from bodysize_addon.assets import REGRESSOR_FILE
from bodysize_addon.errors import BodysizeError
from bodysize_addon.joints import K_NEAREST, N_BODY, JointRegressor

from . import makehuman
from .makehuman import read_base_obj

# Candidate pool: a joint deep in the trunk is far from every surface vertex
# and its K nearest all lie on one side (a convex combination of them cannot
# reach it), so NNLS first chooses among this many nearest vertices, then the
# K largest weights are kept and refitted.
POOL = 1500
# Weight of the sum-to-one row in the NNLS system: large, so the constraint is
# met to ~1e-6 while the data rows keep their metre scale.
SUM_WEIGHT = 100.0
# Ridge on the helper-vertex fits (one example only): spreads the weights over
# the neighbours instead of NNLS's 4-vertex exact solution, which would follow
# a single surface patch.
HELPER_RIDGE = 0.001
HELPER_TOL = 0.005  # m


def _fit_population(
    mean_body: np.ndarray, mean_joint: np.ndarray, bodies: np.ndarray, joints: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Fit one joint: bodies (N, 13380, 3), joints (N, 3) -> indices (k,), weights (k,)."""
    pool = np.argsort(np.linalg.norm(mean_body - mean_joint, axis=1))[:POOL]
    # a subsample of the bodies is enough to choose the support
    w = _nnls_sum1(bodies[::4, pool], joints[::4])
    idx = np.sort(pool[np.argsort(w)[::-1][:k]])
    return idx, _nnls_sum1(bodies[:, idx], joints)


def _nnls_sum1(cand: np.ndarray, joints: np.ndarray, ridge: float = 0.0) -> np.ndarray:
    """Weights w >= 0, sum 1, with cand (N, m, 3) . w ~ joints (N, 3); optional ridge."""
    n, m, _ = cand.shape
    # rows: every body's x, y and z; columns: the m candidate vertices
    rows = [cand.transpose(0, 2, 1).reshape(-1, m), np.full((1, m), SUM_WEIGHT)]
    rhs = [joints.reshape(-1), [SUM_WEIGHT]]
    if ridge:
        rows.append(ridge * np.eye(m))
        rhs.append(np.zeros(m))
    w, _ = nnls(np.vstack(rows), np.concatenate(rhs), maxiter=50 * m)
    # the penalty row leaves the sum ~1e-3 off; exact 1 makes J translation equivariant
    return w / w.sum()


def _fit_helper(body: np.ndarray, point: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Fit one helper vertex on the base mesh alone: body (13380, 3), point (3,)."""
    # one example only: no support selection (a pool fit spreads over
    # hundreds of vertices and its top K do not reproduce the point)
    order = np.argsort(np.linalg.norm(body - point, axis=1))
    idx = np.sort(order[:k])
    w = _nnls_sum1(body[None, idx], point[None], ridge=HELPER_RIDGE)
    if np.linalg.norm(w @ body[idx] - point) > HELPER_TOL:
        # far from the surface (the ground-level root helper, deep neck): an
        # unregularised NNLS over a wider pool is exact with <= 4 vertices
        pool = order[:POOL]
        wp = _nnls_sum1(body[None, pool], point[None])
        top = np.argsort(wp)[::-1][:k]
        idx, w = pool[top], wp[top]
    return idx, w


def rig_helper_vertices() -> list[int]:
    """Helper vertex indices (>= 13,380) that the shipped rigs place bones on."""
    out = set()
    for name in ("rig.default.json", "rig.game_engine.json"):
        rig = json.loads((makehuman.data_dir() / "rigs/standard" / name).read_text())
        for bone in rig.values():
            for end in (bone["head"], bone["tail"]):
                ids = end.get("vertex_indices", [end["vertex_index"]] if "vertex_index" in end else [])
                out.update(int(i) for i in ids if int(i) >= N_BODY)
    return sorted(out)


def build(populations: dict, k: int = K_NEAREST, seed: int = 0, progress=print) -> tuple[JointRegressor, dict]:
    """Fit on the training splits; return the regressor and held-out errors.

    populations: sex -> Population.  The errors dict holds ``names`` and per
    point ``mean_mm`` / ``max_mm`` over the test bodies of both sexes.
    """
    names = populations[next(iter(populations))].joint_names
    train_v, train_j, test_v, test_j = [], [], [], []
    for sex, pop in populations.items():
        if pop.joint_names != names:
            raise BodysizeError(f"{sex} population has different joint names")
        tr, te = split_indices(len(pop.vertices), seed=seed)
        train_v.append(pop.vertices[tr])
        train_j.append(pop.joints[tr])
        test_v.append(pop.vertices[te])
        test_j.append(pop.joints[te])
    train_v = np.concatenate(train_v).astype(np.float64)
    train_j = np.concatenate(train_j).astype(np.float64)
    mean_body, mean_joints = train_v.mean(0), train_j.mean(0)

    indices, weights = [], []
    for j in range(len(names)):
        idx, w = _fit_population(mean_body, mean_joints[j], train_v, train_j[:, j], k)
        indices.append(idx)
        weights.append(w)
    n_joint = len(names)

    base = read_base_obj()["vertices"]
    helpers = rig_helper_vertices()
    for h in helpers:
        idx, w = _fit_helper(base[:N_BODY], base[h], k)
        indices.append(idx)
        weights.append(w)
    reg = JointRegressor(list(names) + [f"vertex-{h}" for h in helpers], np.array(indices), np.array(weights))

    test_v = np.concatenate(test_v).astype(np.float64)
    test_j = np.concatenate(test_j).astype(np.float64)
    err = np.linalg.norm(reg(test_v)[:, :n_joint] - test_j, axis=-1) * 1000.0  # (N_test, J) mm
    helper_err = np.linalg.norm(reg(base[:N_BODY])[n_joint:] - base[helpers], axis=-1) * 1000.0
    stats = {
        "names": list(names),
        "mean_mm": err.mean(0).tolist(),
        "max_mm": err.max(0).tolist(),
        "n_test": int(len(test_v)),
        "k": k,
        "helper_fit_max_mm": float(helper_err.max(initial=0.0)),
        "n_helpers": len(helpers),
    }
    progress(
        f"joint regressor: {n_joint} joints + {len(helpers)} helper vertices, K={k}; held-out "
        f"mean {err.mean():.2f} mm, worst joint mean {err.mean(0).max():.2f} mm, max {err.max():.2f} mm"
    )
    return reg, stats


def save_regressor(reg: JointRegressor, path: str | Path = REGRESSOR_FILE) -> Path:
    path = Path(path)
    np.savez_compressed(
        path, names=np.array(reg.names), indices=reg.indices.astype(np.int32), weights=reg.weights.astype(np.float64)
    )
    return path


def error_table(stats: dict) -> str:
    """Markdown table of the held-out errors: one row per joint (left/right pairs share a row)."""
    rows, seen = [], set()
    for name, mean, mx in zip(stats["names"], stats["mean_mm"], stats["max_mm"]):
        key = name.replace("-l-", "-{l,r}-").replace("-r-", "-{l,r}-")
        if key in seen:
            continue
        seen.add(key)
        rows.append(f"| `{key}` | {mean:.1f} | {mx:.1f} |")
    return "| joint | mean (mm) | max (mm) |\n|---|---:|---:|\n" + "\n".join(rows) + "\n"


def run_cli(args) -> int:
    """``joints --build [--population-dir D] [--k K] [--out F] [--report F] [--markdown F]``."""
    from .population import load_population

    pops = {sex: load_population(Path(args.population_dir) / f"population_{sex}.npz") for sex in ("female", "male")}
    reg, stats = build(pops, k=args.k)
    save_regressor(reg, args.out)
    print(f"wrote {args.out}")
    if args.report:
        Path(args.report).write_text(json.dumps(stats, indent=1))
        print(f"wrote {args.report}")
    if args.markdown:
        Path(args.markdown).write_text(error_table(stats))
        print(f"wrote {args.markdown}")
    return 0
