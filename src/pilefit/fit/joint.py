"""Joint refinement: every texel's eq. 5 against the file's coefficients of every rectified texel.

A DFMF file holds, per rectified texel ``x`` and channel ``c``, the coefficients of its row
vector over the light-view pairs in the file's pair basis ``U_c`` (the values are ``U_c z``).
Under a pile height field the rectified texel ``x`` of view ``v`` shows the first surface point
along its ray, the bilinear blend of four surface texels (:func:`pilefit.btf.synth_height.ray_hits`),
and the truncation to K components happened on those mixed rows, before any registration. The
fit texel by texel through the height map (:class:`pilefit.parallax.RegisteredBTF`) cannot undo
that; this module fits every texel's parameters at once against what the file holds:

``min sum_x || z_x - Q^T m_x(theta) ||^2``, ``m_x = sum_v sum_k w_xvk f_v(theta_{s_xvk})``

with ``Q`` an orthonormal basis of each channel's ``U`` and ``z_x`` the file's coefficients in
it, ``f_v`` the BTF values (eq. 5 times ``cos_i``, with the light-transport terms where the
params carry them) of one view's lights. The model of rectified texel ``x`` is a sparse blend
(:attr:`FormationModel.taps`, ``HW x HW V``) of the surface texels' per-view coefficients
``q_s[v] = Q_v^T f_v(theta_s)`` (:meth:`FormationModel.per_view`).

The solver (:func:`refine_jointly`) is Levenberg-Marquardt: each step solves the damped,
column-scaled linearisation with LSMR (matrix-free: products with the Jacobian are a per-texel
product with its ``(V K C, 11)`` block, then the blend), accepts it if the cost falls and
raises the damping otherwise. Per texel the state is ``[rotation (3), log sigma (2), ks (3),
kd (3)]``; the rotation is local (``R' = R expm([omega]_x)``), the derivatives of the 5
geometric parameters are forward differences, those of ``ks`` and ``kd`` exact (the values are
linear in them). The light-transport terms' weights are held.

Measured (``benchmarks/bench_coefficient_fit.py``; ``docs/registration.md``, "Fitting in the
file's coefficient space"): on a compressed 32 x 32 pile height field, clean data, from the
pipeline's fit through the true height, the medians fall from 7.25 / 7.88 degrees (normal /
tangent) to 0.85 / 1.88 in 3 steps; with the default effects eq. 5 alone absorbs the unmodelled
shadowing into the lobe (the normal improves, the tangent does not). Cost: about 60-90 s per step on 32 x 32 texels on 2 cores, and the
Jacobian takes ``HW V K C 11`` float32 numbers (1.3 GB for 32 x 32 texels, K = 64, the 151
Dome 1 views): an experiment's tool, not yet a pipeline stage.

Scope: the linear colour model (``colour_model`` 0), periodic textures (the rays are marched
with periodic borders). Not bit for bit across machines: LSMR's sums and the QR of the basis go
through BLAS / LAPACK (the pipeline's promise of the same bytes does not cover this step).
"""

from __future__ import annotations

import time

import numpy as np

from ..params import predict
from ..rotations import matrix_to_quat, quat_to_matrix, so3_exp
from ..terms import TERM_CHANNELS

__all__ = ["FormationModel", "refine_jointly", "jacobian_bytes", "JointError", "STATE", "PEAK_PER_JACOBIAN",
           "MAX_RELATIVE_RESIDUAL"]

#: Per texel: rotation (3, local), log sigma_x, log sigma_y, ks (3), kd (3).
STATE = 11
#: Largest Jacobian :func:`refine_jointly` builds unless told otherwise (bytes).
MAX_JACOBIAN_BYTES = 8 << 30
#: Peak memory of a step over the Jacobian's bytes: the float32 blocks, their float64 products
#: in the LSMR operator and the per-view coefficients of the start and the trial.
PEAK_PER_JACOBIAN = 3.5
#: Forward-difference step of the geometric parameters (radians, log sigma).
FD_STEP = 1e-4
#: Largest change per step of the rotation (radians) and of log sigma: a linearisation far
#: outside its validity is cut back (the damping alone lets a few texels jump).
MAX_TURN, MAX_LOG_SIGMA = 0.5, 1.0
#: sigma stays in the fit's bounds (:data:`pilefit.fit.options.DEFAULTS` ``sigma_bounds``).
SIGMA_BOUNDS = (1e-3, 1e3)
MODEL = ("kd", "ks", "basis", "sigma")
#: The judge of a refinement: where the joint model is right it explains the file's coefficients
#: to 0.3-1.3 % (relative RMS) after the steps; through a height map 0.1 texel or more off it
#: stays at 4.4-16 % while the parameters leave the truth (``docs/registration.md``). A result
#: above this is not to be trusted.
MAX_RELATIVE_RESIDUAL = 0.03


class JointError(ValueError):
    """Input the joint refinement cannot take (names the file and the problem)."""


def jacobian_bytes(n_texels, n_views, n_lights, components, channels=3):
    """Bytes of the float32 Jacobian blocks: ``n_texels n_views components channels 11 4``."""
    del n_lights  # the blocks are per view: the lights are summed into the coefficients
    return int(n_texels) * int(n_views) * int(components) * int(channels) * STATE * 4


class FormationModel:
    """The file's coefficients and the image formation of its rectified texels.

    Parameters
    ----------
    btf : pilefit.btf.BTF   a DFMF file, linear colour model, ``W x H`` texels.
    height : (H, W) float   the pile's height above the rectification plane, texels.
    """

    def __init__(self, btf, height):
        from scipy.sparse import csr_matrix

        from ..btf.synth_height import ray_hits
        from ..parallax import view_shifts
        from ..parallax.taps import bilinear_taps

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
        yy, xx = np.mgrid[0:H, 0:W]
        hx, hy = ray_hits(h, view_shifts(btf.views), xx.ravel().astype(float), yy.ravel().astype(float))
        idx, w = bilinear_taps(hx, hy, W, H, "wrap")  # (V, HW, 4)
        vv = np.broadcast_to(np.arange(V)[:, None, None], idx.shape)
        xs = np.broadcast_to(np.arange(H * W)[None, :, None], idx.shape)
        #: (HW, HW V) sparse: rectified texel x <- surface texel s in view v (column s V + v)
        self.taps = csr_matrix((w.ravel(), (xs.ravel(), (idx * V + vv).ravel())), shape=(H * W, H * W * V))
        self._tapsT = self.taps.T.tocsr()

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


def _flat(params, n):
    """The model's maps over the texels: (n, k) arrays, the term channels (n,)."""
    out = {}
    for k, a in params.items():
        if k in MODEL:
            out[k] = np.asarray(a, dtype=np.float64).reshape(n, -1)
        elif k in TERM_CHANNELS.values() and np.size(a) == n:
            out[k] = np.asarray(a, dtype=np.float64).reshape(n)
    return out


def _moved(P, d):
    """Params after the state change ``d`` (HW, 11), each guard applied where it happens."""
    turn = d[:, :3]
    norm = np.linalg.norm(turn, axis=1, keepdims=True)
    turn = turn * np.minimum(1.0, MAX_TURN / np.maximum(norm, 1e-300))  # a step past its validity is cut
    R = quat_to_matrix(P["basis"]) @ so3_exp(turn)
    ls = np.log(P["sigma"]) + np.clip(d[:, 3:5], -MAX_LOG_SIGMA, MAX_LOG_SIGMA)
    out = dict(P)
    out.update(basis=matrix_to_quat(R), sigma=np.clip(np.exp(ls), *SIGMA_BOUNDS),
               ks=np.maximum(P["ks"] + d[:, 5:8], 0.0), kd=np.maximum(P["kd"] + d[:, 8:11], 0.0))  # albedos >= 0
    return out


def _jacobian(model, P, q0):
    """Per-texel blocks ``d q_s / d theta_s``: (HW, V K C, 11) float32."""
    n = model.n_texels
    J = np.empty((n, q0.shape[1], STATE), np.float32)
    for j in range(5):  # geometry: forward differences
        d = np.zeros((n, STATE))
        d[:, j] = FD_STEP
        J[..., j] = (model.per_view(_moved(P, d)) - q0) / FD_STEP
    one, zero = np.ones_like(P["ks"]), np.zeros_like(P["ks"])
    for j0, part in ((5, dict(P, ks=one, kd=zero)), (8, dict(P, ks=zero, kd=one))):  # albedos: exact
        qa = model.per_view(part).reshape(n, model.V, model.K, model.C)
        for c in range(model.C):
            col = np.zeros_like(qa)
            col[..., c] = qa[..., c]
            J[..., j0 + c] = col.reshape(n, -1)
    return J


def refine_jointly(btf, height, params, iterations=4, lsmr_iterations=40, damping=1e-2,
                   max_jacobian_bytes=MAX_JACOBIAN_BYTES, progress=None):
    """Refine every texel's parameters jointly against the file's coefficients (module docstring).

    Parameters
    ----------
    btf : pilefit.btf.BTF     DFMF, linear colour model.
    height : (H, W) float     the pile's height (texels), e.g. ``pilefit register``'s map.
    params : dict             a fit's maps: ``basis`` (H, W, 4), ``sigma`` (H, W, 2), ``ks``,
        ``kd`` (H, W, 3), optional term channels (held); the start.
    iterations : int >= 0     Levenberg-Marquardt steps (accepted or not).
    lsmr_iterations : int >= 1   LSMR iterations per step.
    damping : float > 0       the starting damping (relative to the column-scaled problem).
    max_jacobian_bytes : int  refuse larger problems (:func:`jacobian_bytes`).
    progress : callable(str) or None   one line per step.

    Returns
    -------
    (params, report): the refined maps (the input's shapes; other keys kept) and a dict with
    ``cost`` (the cost before and after each step, 0.5 sum of squared coefficient residuals),
    ``relative_residual`` (the same as the RMS residual over the file's coefficients' RMS; above
    :data:`MAX_RELATIVE_RESIDUAL` the image formation, i.e. the height map, is not right),
    ``accepted`` (per step), ``seconds``.
    """
    from scipy.sparse.linalg import LinearOperator, lsmr

    H, W = btf.height, btf.width
    n = H * W
    where = getattr(btf, "path", "BTF")
    if int(iterations) != iterations or iterations < 0 or int(lsmr_iterations) < 1 or not damping > 0:
        raise JointError(f"{where}: iterations must be >= 0, lsmr_iterations >= 1 and damping > 0")
    P = _flat(params, n)
    missing = [k for k in MODEL if k not in P]
    if missing or not all(np.all(np.isfinite(a)) for a in P.values()):
        raise JointError(f"{where}: the start must hold finite {', '.join(MODEL)} maps of {H} x {W} texels"
                         + (f" (missing {', '.join(missing)})" if missing else ""))
    if P["ks"].shape[1] != 3 or P["kd"].shape[1] != 3 or np.any(P["sigma"] <= 0):
        raise JointError(f"{where}: the start needs RGB ks and kd and positive sigma")
    need = jacobian_bytes(n, len(btf.views), len(btf.lights), max(btf.components), len(btf.components))
    if need > max_jacobian_bytes:
        raise JointError(f"{where}: the joint refinement of {W} x {H} texels needs {need / 2**30:.1f} GiB for its "
                         f"Jacobian, more than the {max_jacobian_bytes / 2**30:.1f} GiB allowed")
    model = FormationModel(btf, height)
    t0 = time.perf_counter()
    q = model.per_view(P)
    r = model.residual(q)
    cost = 0.5 * float(np.sum(r * r))
    report = {"cost": [cost], "accepted": [], "seconds": 0.0}
    norm = float(np.linalg.norm(model.Z))
    lam = float(damping)
    cw = np.asarray(model._tapsT.multiply(model._tapsT).sum(1)).reshape(n, model.V)  # sum_x w^2 per (s, v)
    J = D = None
    for it in range(int(iterations)):
        if J is None:  # after a rejected step the state, hence the Jacobian and its scales, are the same
            J = _jacobian(model, P, q)
            # column scales: each parameter's Jacobian norm, the cross terms of a rectified texel's
            # views left out (a scale, not the solution: it only conditions LSMR)
            norms = np.einsum("svkj,sv->sj", np.square(J.reshape(n, model.V, -1, STATE), dtype=np.float64), cw)
            D = np.sqrt(np.maximum(norms, 1e-300))

        def mv(x, J=J, D=D):
            return model.blend(np.einsum("spj,sj->sp", J, x.reshape(n, STATE) / D)).ravel()

        def rmv(y, J=J, D=D):
            return (np.einsum("spj,sp->sj", J, model.blend_adjoint(y.reshape(n, -1))) / D).ravel()

        op = LinearOperator((r.size, n * STATE), matvec=mv, rmatvec=rmv, dtype=np.float64)
        d = lsmr(op, r.ravel(), damp=np.sqrt(lam), maxiter=int(lsmr_iterations))[0].reshape(n, STATE) / D
        Pn = _moved(P, d)
        qn = model.per_view(Pn)
        rn = model.residual(qn)
        cn = 0.5 * float(np.sum(rn * rn))
        ok = bool(np.isfinite(cn) and cn < cost)
        if ok:
            P, q, r, cost, lam = Pn, qn, rn, cn, max(lam / 3.0, 1e-8)
            J = D = None  # a new state: linearise again
        else:
            lam *= 10.0
        report["cost"].append(cost)
        report["accepted"].append(ok)
        if progress is not None:
            progress(f"joint step {it + 1}/{iterations}: cost {cost:.6g} ({'accepted' if ok else 'rejected'}), "
                     f"damping {lam:.3g}, {time.perf_counter() - t0:.0f} s")
    report["seconds"] = time.perf_counter() - t0
    # relative RMS of the coefficient residual: the judge (MAX_RELATIVE_RESIDUAL); 0 for an empty file
    report["relative_residual"] = [float(np.sqrt(2.0 * c) / norm) if norm > 0 else 0.0 for c in report["cost"]]
    out = dict(params)
    for k in MODEL:
        out[k] = P[k].reshape(np.shape(params[k])).astype(np.asarray(params[k]).dtype)
    return out, report

