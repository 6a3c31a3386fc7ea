"""The image formation of a compressed BTF under a pile height field, in the file's coefficients.

A DFMF file holds, per rectified texel ``x`` and channel ``c``, the coefficients of its row
vector over the light-view pairs in the file's pair basis ``U_c`` (the values are ``U_c z``).
Under a pile height field ``h`` the rectified texel ``x`` of view ``v`` shows the first surface
point along its ray, ``X = x + z t_v`` with ``z = h(X)`` (:func:`pilefit.btf.synth_height.ray_hits`),
the bilinear blend of four surface texels, and the truncation to K components happened on those
mixed rows. :class:`FormationModel` predicts the file's coefficients from every texel's
parameters: ``m_x = sum_v sum_k w_xvk q_{s_xvk}[v]`` with ``q_s[v] = Q_v^T f_v(theta_s)`` the
per-view coefficients of texel ``s`` (``Q`` an orthonormal basis of each channel's ``U``, ``f_v``
the BTF values of one view's lights), and their derivative in the height: the hit moves with
``dz / dh_j = w_j(X) / (1 - t_v . grad h(X))`` (implicit differentiation of ``z = h(x + z t_v)``),
so ``dm_x / dh_j = sum_v (t_v . grad m_v(X)) dz_xv / dh_j``, four heights per ray.

Scope: the linear colour model, periodic textures (the rays are marched with periodic borders).
"""

from __future__ import annotations

import numpy as np

from ..params import predict

__all__ = ["FormationModel", "JointError", "MIN_ENTRY", "cell_gradient"]

def cell_gradient(v0, v1, v2, v3, fx, fy):
    """The gradient (d/dcol, d/drow) of a bilinear blend in its cell, from its four corners
    (the order of :func:`pilefit.parallax.taps.bilinear_taps`) and the fractions ``fx, fy``."""
    return (1 - fy) * (v1 - v0) + fy * (v3 - v2), (1 - fx) * (v2 - v0) + fx * (v3 - v1)


#: Smallest ``1 - t . grad h`` where a ray enters the pile (caps the hit's derivative at a silhouette).
MIN_ENTRY = 0.2


class JointError(ValueError):
    """Input the joint refinement cannot take (names the file and the problem)."""


class FormationModel:
    """The file's coefficients and the image formation of its rectified texels.

    Parameters
    ----------
    btf : pilefit.btf.BTF   a DFMF file, linear colour model, ``W x H`` texels.
    height : (H, W) float   the pile's height above the rectification plane, texels.
    """

    def __init__(self, btf, height):
        from ..parallax import view_shifts

        where = getattr(btf, "path", "BTF")
        if getattr(btf, "format", None) != "DFMF" or getattr(btf, "colour_model", None) != 0:
            raise JointError(f"{where}: the joint refinement needs a DFMF file with the linear colour model")
        if len(set(btf.components)) != 1:
            # guard: the coefficients are stacked channel by channel at one K; a channel with fewer
            # components would leave basis directions the file does not hold, biasing the residual
            raise JointError(f"{where}: the joint refinement needs the same number of components in every "
                             f"channel, got {list(btf.components)}")
        H, W = btf.height, btf.width
        h = np.asarray(height, dtype=np.float64)
        if h.shape != (H, W) or not np.all(np.isfinite(h)):
            raise JointError(f"{where}: the height map must be a finite ({H}, {W}) array, got shape {h.shape}")
        self.btf, self.shape = btf, (H, W)
        L, V = len(btf.lights), len(btf.views)
        self.L, self.V = L, V
        self.wi = np.repeat(btf.lights[None], V, 0).reshape(-1, 3)  # row v L + l
        self.wo = np.repeat(btf.views, L, 0)
        U = btf._u32().astype(np.float64)  # (C', rows, Kmax), zero-padded
        S = btf.coefficients(np.arange(H * W)).astype(np.float64)  # (C', HW, Kmax)
        K = U.shape[2]
        self.Q = np.zeros(U.shape)
        Z = np.zeros((H * W, K, len(U)))
        for c in range(len(U)):
            q, r = np.linalg.qr(U[c])  # U = Q R: a value U s = Q (R s)
            self.Q[c], Z[..., c] = q, S[c] @ r.T
        self.K, self.C = K, len(U)
        self.Z = Z.reshape(H * W, -1)  # (HW, K C)
        self._Qv = self.Q.reshape(self.C, V, L, K)
        self.shifts = view_shifts(btf.views)
        self.set_height(h)

    def set_height(self, height):
        """Trace every rectified texel's ray through ``height`` (H, W) and build the blend's taps.

        Besides :attr:`taps` it keeps, per view and rectified texel, the hit's four surface
        texels, its fractions in their cell and ``dz / dh`` of its four heights (:meth:`height_slopes`).
        """
        from scipy.sparse import csr_matrix

        from ..btf.synth_height import ray_hits
        from ..parallax.taps import bilinear_taps

        H, W = self.shape
        V, n = self.V, H * W
        h = np.asarray(height, dtype=np.float64)
        yy, xx = np.mgrid[0:H, 0:W]
        # 20 bisections: the hit to 1e-7 texel, below the height steps' differences
        hx, hy = ray_hits(h, self.shifts, xx.ravel().astype(float), yy.ravel().astype(float), bisections=20)
        idx, w = bilinear_taps(hx, hy, W, H, "wrap")  # (V, HW, 4)
        vv = np.broadcast_to(np.arange(V)[:, None, None], idx.shape)
        xs = np.broadcast_to(np.arange(n)[None, :, None], idx.shape)
        self.height = h
        #: (HW, HW V) sparse: rectified texel x <- surface texel s in view v (column s V + v)
        self.taps = csr_matrix((w.ravel(), (xs.ravel(), (idx * V + vv).ravel())), shape=(n, n * V))
        self._tapsT = self.taps.T.tocsr()
        self._idx = idx
        self._frac = (hx - np.floor(hx), hy - np.floor(hy))
        # the hit z solves z = h(x + z t): dz / dh_j = w_j / (1 - t . grad h); the ray enters the
        # pile from above, so the denominator is >= 0; guard: at a silhouette (grazing entry) it
        # goes to 0 and the derivative is capped at 1 / MIN_ENTRY
        gx, gy = cell_gradient(*np.moveaxis(h.ravel()[idx], -1, 0), *self._frac)
        entry = 1.0 - (self.shifts[:, :1] * gx + self.shifts[:, 1:] * gy)
        self._dz = w / np.maximum(entry, MIN_ENTRY)[..., None]  # (V, HW, 4): d z_xv / d h_(idx)

    def geometry(self):
        """The state :meth:`set_height` builds (to restore it with :meth:`restore`)."""
        return (self.height, self.taps, self._tapsT, self._idx, self._frac, self._dz)

    def restore(self, geometry):
        (self.height, self.taps, self._tapsT, self._idx, self._frac, self._dz) = geometry

    def height_slopes(self, q):
        """``a_xv = t_v . grad m_v`` at each hit: how rectified texel ``x``'s coefficients in view
        ``v`` change per texel the hit moves along the view's shift, (HW, V, K C) float64.

        ``q`` (HW, V K C) per-view coefficients (:meth:`per_view`); ``grad m_v`` is the gradient
        of their bilinear blend in the hit's cell.
        """
        n, V = self.n_texels, self.V
        q3 = q.reshape(n, V, -1)
        a = np.empty_like(q3)
        fx, fy = self._frac
        for v in range(V):
            qk = q3[self._idx[v], v]  # (HW, 4, K C)
            gx, gy = cell_gradient(*np.moveaxis(qk, 1, 0), fx[v][:, None], fy[v][:, None])
            a[:, v] = self.shifts[v, 0] * gx + self.shifts[v, 1] * gy
        return a

    def height_product(self, a, dh):
        """The modelled coefficients' change for a height change ``dh`` (HW,): (HW, K C)."""
        dz = np.einsum("vxk,vxk->vx", self._dz, dh[self._idx])  # (V, HW)
        return np.einsum("xv,xvp->xp", dz.T, a)

    def height_adjoint(self, a, r):
        """The transpose of :meth:`height_product`: (HW, K C) -> (HW,)."""
        s = np.einsum("xvp,xp->vx", a, r)  # (V, HW)
        return np.bincount(self._idx.ravel(), (self._dz * s[..., None]).ravel(), minlength=self.n_texels)

    def height_scales(self, a):
        """Each height's Jacobian column norm, the cross terms left out: (HW,)."""
        s = np.einsum("xvp,xvp->vx", a, a)
        return np.sqrt(np.bincount(self._idx.ravel(), (self._dz ** 2 * s[..., None]).ravel(),
                                   minlength=self.n_texels))

    @property
    def n_texels(self):
        return self.shape[0] * self.shape[1]

    def per_view(self, params, chunk=16):
        """Every texel's per-view coefficients ``q_s[v] = Q_v^T f_v(theta_s)``: (HW, V K C) float64.

        ``params``: flat arrays over the texels (``basis`` (HW, 4), ``sigma`` (HW, 2), ``ks``,
        ``kd`` (HW, C) and any term channels).
        """
        n_all = self.n_texels
        out = np.empty((n_all, self.V * self.K * self.C))
        for i in range(0, n_all, chunk):
            sl = slice(i, min(i + chunk, n_all))
            out[sl] = self.project(self.values({k: a[sl] for k, a in params.items()}))
        return out

    def values(self, params):
        """The BTF values of texels' params (flat arrays over n texels) at every pair: (n, rows, C)."""
        n = len(params["kd"])
        return predict(np.broadcast_to(self.wi, (n,) + self.wi.shape), np.broadcast_to(self.wo, (n,) + self.wo.shape),
                       params)

    def project(self, f):
        """Per-view coefficients of row vectors ``f`` (n, rows, C): (n, V K C), ``Q_v^T f_v`` per channel."""
        n = len(f)
        q = np.einsum("cvlk,nvlc->nvkc", self._Qv, f.reshape(n, self.V, self.L, -1)[..., :self.C])
        return q.reshape(n, -1)

    def own_taps(self, texel):
        """The rectified texels that show surface texel ``texel`` and its weight there per view:
        ``(x (m,) int, w (m, V))``."""
        cols = self.taps[:, texel * self.V:(texel + 1) * self.V].tocoo()
        xs, inv = np.unique(cols.row, return_inverse=True)
        w = np.zeros((len(xs), self.V))
        np.add.at(w, (inv, cols.col), cols.data)
        return xs, w

    def blend(self, q):
        """The rectified texels' modelled coefficients from per-view ones: (HW, K C)."""
        return self.taps @ q.reshape(self.n_texels * self.V, -1)

    def blend_adjoint(self, r):
        """The transpose of :meth:`blend`: (HW, K C) -> (HW, V K C)."""
        return (self._tapsT @ r).reshape(self.n_texels, -1)

    def residual(self, q):
        return self.Z - self.blend(q)
