"""Decode rotation-invariant deformation codes back into vertex positions.

:class:`Decoder` inverts :mod:`bodysize_addon.encoding` for one template.  All
matrix set-up and both sparse factorisations happen once, in ``__init__``;
``decode`` only does back-substitutions and batched 3x3 algebra.

1. Absolute rotations V_k.  The code gives, per directed neighbour pair
   (k, j), a relative rotation ``R_kj`` with the wanted ``V_j = V_k R_kj``; the
   two directions of each dual edge are averaged (as sign-aligned
   quaternions) into one ``R_e``.  Integrating them along a breadth-first
   spanning tree of the triangle dual graph (root: a central triangle, pinned
   to the identity) gives a start that is exact for an exact code.  For a code
   that is not exactly consistent (blends, noise, PCA reconstructions)
   Gauss-Newton steps then minimise ``sum_e |log((V_k R_e)^-1 V_j)|^2``.  With
   the update ``V <- exp(phi) V`` expressed in the global frame, each step's
   normal matrix is exactly the dual-graph Laplacian (root eliminated),
   independent of the body: it is factorised once and each step is one
   back-substitution with three right-hand sides.  Finally the global rotation
   is removed so that the area-weighted mean rotation is the identity: decoded
   bodies come out in the template's orientation whichever triangle was pinned.
2. Deformation gradients ``M_k = V_k U_k``.
3. Positions by the Poisson least squares
   ``sum over triangle edges (a, b) of |x_b - x_a - M_k (t_b - t_a)|^2``
   (t the template).  Sumner & Popovic's fourth vertices are eliminated: only
   the in-plane edges enter, which determine the surface for an exact code
   (the fourth vertex only made M_k a full 3x3 in the encoding).  The matrix
   (uniform edge weights, vertex 0 pinned) is fixed and factorised once; the
   result is translated so its centroid is the template's centroid.

A Decoder keeps per-call diagnostics (``last_*``) and is not thread-safe.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.sparse import linalg as spla

from . import quaternions
from .encoding import CODE_SIZE, ROTATION_COLUMNS, codec_tables, polar, stretch_components
from .errors import BodysizeError
from .template import Template, load_template


class Decoder:
    """Decoder for one template: expensive set-up once, cheap ``decode`` per body.

    tol:      Gauss-Newton stops when the largest rotation update is below this (radians).
    max_iter: at most this many Gauss-Newton steps per body.

    Attributes
    ----------
    neighbours : (n_t, 3) int64, the triangle across each edge (encoding order).
    root : int, the triangle pinned to the identity rotation in the solve.
    tree_depth : int, depth of the spanning tree used for the start.
    factorizations : int, sparse factorisations done so far (2, both in ``__init__``).
    last_iterations : int, Gauss-Newton steps of the most recent decode.
    last_step : float, radians, largest rotation update of its last step.
    last_costs : list of float, rad^2, the rotation mismatch cost before each step.
    """

    def __init__(self, template: Template | None = None, tol: float = 1e-4, max_iter: int = 2):
        self.template = template if template is not None else load_template()
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.factorizations = 0
        self.last_iterations = 0
        self.last_step = 0.0
        self.last_costs: list[float] = []
        tris, _, nb = codec_tables(self.template)
        self.triangles = tris
        self.neighbours = nb
        n_t = len(tris)
        self.n_triangles = n_t
        self.n_vertices = len(self.template.vertices)

        # Undirected dual edges e = (k, j), k < j, with the code pairs k -> j and j -> k.
        pk = np.repeat(np.arange(n_t), 3)
        pj = nb.ravel()
        fwd = np.flatnonzero(pk < pj)
        rev_slot = np.argmax(nb[pj[fwd]] == pk[fwd, None], axis=1)
        self._ek, self._ej = pk[fwd], pj[fwd]
        self._pair_fwd, self._pair_rev = fwd, 3 * pj[fwd] + rev_slot
        n_e = len(fwd)
        dual = sparse.csr_matrix((np.ones(3 * n_t), (pk, pj)), shape=(n_t, n_t))
        self.root = self._central_triangle(dual)
        free = np.ones(n_t, bool)
        free[self.root] = False
        self._free = free
        # Gauss-Newton right-hand side: +g at k, -g at j, root row dropped.
        div = sparse.csr_matrix(
            (np.r_[np.ones(n_e), -np.ones(n_e)], (np.r_[self._ek, self._ej], np.r_[np.arange(n_e), np.arange(n_e)])),
            shape=(n_t, n_e),
        )[free]
        self._div = div
        self._tree_levels(dual)
        self._div_loose = div[:, self._loose].tocsr()
        lap = sparse.diags(np.asarray(dual.sum(axis=1)).ravel()) - dual
        self._rot_lu = self._factorise(lap[free][:, free])

        vt = self.template.vertices
        fr = tris[:, [0, 1, 2]].ravel()
        to = tris[:, [1, 2, 0]].ravel()
        # template edges as (edge, coordinate, triangle) components, for the elementwise products of decode
        self._edge_components = np.ascontiguousarray((vt[to] - vt[fr]).reshape(n_t, 3, 3).transpose(1, 2, 0))
        n_e = len(fr)
        rows = np.r_[np.arange(n_e), np.arange(n_e)]
        inc = sparse.csr_matrix(
            (np.r_[-np.ones(n_e), np.ones(n_e)], (rows, np.r_[fr, to])), shape=(n_e, self.n_vertices)
        )
        inc_free = inc[:, 1:].tocsc()
        self._pos_rhs = inc_free.T.tocsr()
        self._pos_lu = self._factorise(inc_free.T @ inc_free)
        self._centroid = vt.mean(axis=0)

        e1 = vt[tris[:, 1]] - vt[tris[:, 0]]
        e2 = vt[tris[:, 2]] - vt[tris[:, 0]]
        area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
        self._area = area / area.sum()

    # ----------------------------------------------------------------- set-up
    def _factorise(self, matrix):
        self.factorizations += 1
        # Both matrices are SPD graph Laplacians: a symmetric minimum-degree ordering and
        # no pivoting keep L = U^T-shaped factors, whose back-substitution is ~4x faster
        # than SuperLU's default partial-pivoting factors.
        return spla.splu(
            sparse.csc_matrix(matrix),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )

    @staticmethod
    def _central_triangle(dual) -> int:
        """Middle of a long breadth-first path: a root that keeps the tree shallow."""
        order, _ = csgraph.breadth_first_order(dual, 0, directed=True, return_predecessors=True)
        if len(order) != dual.shape[0]:
            raise BodysizeError("template triangle mesh is not connected")
        far = order[-1]
        order, pred = csgraph.breadth_first_order(dual, far, directed=True, return_predecessors=True)
        path = [order[-1]]
        while path[-1] != far:
            path.append(pred[path[-1]])
        return int(path[len(path) // 2])

    def _tree_levels(self, dual) -> None:
        """Breadth-first tree from the root: its edges sorted by depth, and the edges off it."""
        order, pred = csgraph.breadth_first_order(dual, self.root, directed=True, return_predecessors=True)
        depth = np.zeros(self.n_triangles, np.int64)
        for node in order[1:]:
            depth[node] = depth[pred[node]] + 1
        child = order[1:]
        child = child[np.argsort(depth[child], kind="stable")]
        parent = pred[child]
        lo, hi = np.minimum(parent, child), np.maximum(parent, child)
        # Dual edge index of each tree edge, by matching (k, j) keys.
        n = self.n_triangles
        keys = self._ek * n + self._ej
        sorter = np.argsort(keys)
        edge = sorter[np.searchsorted(keys, lo * n + hi, sorter=sorter)]
        self._tree_child, self._tree_parent, self._tree_edge = child, parent, edge
        # The code's rotation maps k to j; down the tree it must map parent to child.
        self._tree_flip = parent > child
        d = depth[child]
        self.tree_depth = int(d.max())
        self._level_bounds = np.searchsorted(d, np.arange(1, self.tree_depth + 2))
        loose = np.ones(len(self._ek), bool)
        loose[edge] = False
        self._loose = np.flatnonzero(loose)

    # ----------------------------------------------------------------- decode
    def _check_code(self, code: np.ndarray, batch: bool) -> np.ndarray:
        c = np.asarray(code, dtype=np.float64)
        want = (self.n_triangles, CODE_SIZE)
        if c.ndim != (3 if batch else 2) or c.shape[-2:] != want:
            lead = "(B, " if batch else "("
            raise BodysizeError(f"code has shape {c.shape}, expected {lead}{want[0]}, {want[1]})")
        if not np.all(np.isfinite(c)):
            raise BodysizeError("code contains NaN or infinite numbers")
        return c

    def _mismatch(self, q: np.ndarray, rel: np.ndarray, edges) -> np.ndarray:
        """Per dual edge, log((V_k R_e)^-1 V_j) expressed in the global frame: (len(edges), 3).

        q: absolute rotations, rel: edge rotations, both (4, .) quaternions.  In
        the global frame the mismatch is V_j (V_k R_e)^-1 (conjugated by V_j).
        """
        qk_re = quaternions.multiply(q[:, self._ek[edges]], rel[:, edges])
        return quaternions.log(quaternions.multiply(q[:, self._ej[edges]], quaternions.conjugate(qk_re)))

    def _rotations(self, code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(V as solved, root pinned, as (3, 3, n_t) components; their area-weighted mean rotation (3, 3)).

        ``mean.T @ V_k`` are the rotations in the template's orientation.
        """
        # Quaternions throughout ((4, n), quaternions.py): the products over the 40,134 dual
        # edges cost a fraction of the same products as 3x3 matrices.
        rv = code[:, ROTATION_COLUMNS].reshape(-1, 3)
        # An exact code has R_jk = R_kj^T; average the two estimates of each edge as
        # quaternions of matching sign (rotation vectors near pi may differ in sign).
        q_all = quaternions.from_rotvec(rv)
        qf = q_all[:, self._pair_fwd]
        qr = quaternions.conjugate(q_all[:, self._pair_rev])  # the rotation of -r: R_jk^T
        qr *= np.where(np.einsum("an,an->n", qf, qr) < 0.0, -1.0, 1.0)
        rel = quaternions.normalised(qf + qr)
        self.last_iterations, self.last_step = 0, 0.0
        self.last_costs = []
        q = self._tree_start(rel)
        # tree edges match exactly after the integration: only the loose edges carry mismatch
        g, div, steps = self._mismatch(q, rel, self._loose), self._div_loose, self.max_iter
        for it in range(steps):
            self.last_costs.append(float(np.sum(g * g)))
            if np.abs(g).max() < 1e-10:
                break
            # Gauss-Newton step: minimise sum_e |phi_j - phi_k + g_e|^2 with phi_root = 0.
            phi = np.zeros((self.n_triangles, 3))
            phi[self._free] = self._rot_lu.solve(np.asarray(div @ g))
            q = quaternions.multiply(quaternions.from_rotvec(phi), q)
            self.last_iterations = it + 1
            self.last_step = float(np.abs(phi).max())
            if self.last_step < self.tol or it + 1 == steps:
                break
            g, div = self._mismatch(q, rel, slice(None)), self._div
        v = quaternions.matrix_components(q)
        return v, polar(v @ self._area)[0]

    def _tree_start(self, rel: np.ndarray) -> np.ndarray:
        """(4, n_t) rotations integrated from the root down the spanning tree (exact on tree edges)."""
        down = rel[:, self._tree_edge]
        down[:3, self._tree_flip] *= -1.0  # the inverse rotation maps parent to child there
        step = quaternions.right_matrices(down)  # (n_tree, 4, 4): q_child = q_parent down
        q = np.empty((self.n_triangles, 4))
        q[self.root] = (0.0, 0.0, 0.0, 1.0)
        child, parent, bounds = self._tree_child, self._tree_parent, self._level_bounds
        for a, b in zip(bounds[:-1], bounds[1:]):
            q[child[a:b]] = (step[a:b] @ q[parent[a:b], :, None])[:, :, 0]
        return np.ascontiguousarray(q.T)

    def absolute_rotations(self, code: np.ndarray) -> np.ndarray:
        """Per-triangle rotations V (n_t, 3, 3) from a code (n_t, 15), template orientation."""
        v, mean = self._rotations(self._check_code(code, batch=False))
        return mean.T @ np.moveaxis(v, 2, 0)

    def _positions(self, target: np.ndarray, turn: np.ndarray | None) -> np.ndarray:
        """Vertices (n_v, 3) metres best matching the wanted triangle edges ``target`` (3 n_t, 3), metres.

        Least squares over all triangle edges (triangle by triangle, in template edge
        order), then translated so the centroid is the template's.  ``turn`` (3, 3): the
        result for edges turned by it (the solve commutes with a global rotation, which
        is cheaper on the vertices than on every edge).
        """
        x = np.zeros((self.n_vertices, 3))
        x[1:] = self._pos_lu.solve(np.asarray(self._pos_rhs @ target))
        x -= x.mean(axis=0)
        if turn is not None:
            x = x @ turn.T
        return x + self._centroid

    def _decode_one(self, c: np.ndarray) -> np.ndarray:
        v, mean = self._rotations(c)
        # Wanted edges V_k U_k e for the three template edges e of each triangle, by components
        # ((n_t,) arrays): a quarter of the time of stacked 3x3 matrices and batched matmul.
        u = stretch_components(c)
        target = np.empty((self.n_triangles, 3, 3))
        for edge, (e0, e1, e2) in enumerate(self._edge_components):
            y0, y1, y2 = (u[a][0] * e0 + u[a][1] * e1 + u[a][2] * e2 for a in range(3))
            for a in range(3):
                target[:, edge, a] = v[a, 0] * y0 + v[a, 1] * y1 + v[a, 2] * y2
        # the mean rotation is removed from the vertices (the template's orientation)
        return self._positions(target.reshape(-1, 3), turn=mean.T)

    def decode(self, code: np.ndarray) -> np.ndarray:
        """One body: code (n_t, 15) -> vertices (n_v, 3) float64 metres, template frame."""
        return self._decode_one(self._check_code(code, batch=False))

    def decode_many(self, codes: np.ndarray) -> np.ndarray:
        """A batch: codes (B, n_t, 15) -> vertices (B, n_v, 3) float64 metres."""
        c = self._check_code(codes, batch=True)
        out = np.empty((len(c), self.n_vertices, 3))
        for i, one in enumerate(c):
            out[i] = self._decode_one(one)
        return out
