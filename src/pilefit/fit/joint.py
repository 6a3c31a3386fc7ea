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

With ``fit_height`` the height map is one more unknown per texel: the rays' hits move with it
(:meth:`FormationModel.height_slopes`, four heights per ray and view, analytic), the blend is
traced again after each step, a step changes a height by at most :data:`MAX_DH`, and an optional
smoothness term (``height_smoothness``) ties neighbours. ``fit_params=False`` refines the height
alone (no Jacobian of eq. 5: a step costs a trace and a blend). The heights are far better
determined by the file than by the register stage's estimate (a few hundredths of a texel
change the residual), but the parameters are that sensitive to them too: while the height is
wrong the parameters absorb its error (``docs/registration.md``, "The height in the joint fit"):
about 1 degree of normal and 2 of tangent per 0.01 texel of height error, started at the truth
(``benchmarks/bench_height_sensitivity.py``, "How exact the height must be").

Measured (``benchmarks/bench_coefficient_fit.py``; ``docs/registration.md``, "Fitting in the
file's coefficient space"): on a compressed 32 x 32 pile height field, clean data, from the
pipeline's fit through the true height, the medians fall from 7.25 / 7.88 degrees (normal /
tangent) to 0.85 / 1.88 in 3 steps; with the default effects eq. 5 alone absorbs the unmodelled
shadowing into the lobe (the normal improves, the tangent does not). Cost: about 60-90 s per
step on 32 x 32 texels on 2 cores, and the
Jacobian takes ``HW V K C 11`` float32 numbers (1.3 GB for 32 x 32 texels, K = 64, the 151
Dome 1 views): an experiment's tool, not yet a pipeline stage.

Scope: the linear colour model (``colour_model`` 0), periodic textures (the rays are marched
with periodic borders). Not bit for bit across machines: LSMR's sums and the QR of the basis go
through BLAS / LAPACK (the pipeline's promise of the same bytes does not cover this step).
"""

from __future__ import annotations

import time

import numpy as np

from ..rotations import matrix_to_quat, quat_to_matrix, so3_exp
from ..terms import TERM_CHANNELS
from .formation import FormationModel, JointError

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
#: Largest height change per step (texels), as MAX_TURN for the rotation.
MAX_DH = 0.5
#: Damping past which the steps are too short to matter (the column-scaled problem): stop.
MAX_DAMPING = 1e3
MODEL = ("kd", "ks", "basis", "sigma")
#: The judge of a refinement: where the joint model is right it explains the file's coefficients
#: to 0.3-1.3 % (relative RMS) after the steps; through a height map 0.1 texel or more off it
#: stays at 4.4-16 % while the parameters leave the truth (``docs/registration.md``). A result
#: above this is not to be trusted.
MAX_RELATIVE_RESIDUAL = 0.03


def jacobian_bytes(n_texels, n_views, n_lights, components, channels=3):
    """Bytes of the float32 Jacobian blocks: ``n_texels n_views components channels 11 4``."""
    del n_lights  # the blocks are per view: the lights are summed into the coefficients
    return int(n_texels) * int(n_views) * int(components) * int(channels) * STATE * 4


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
                   max_jacobian_bytes=MAX_JACOBIAN_BYTES, progress=None, fit_height=False, height_bounds=None,
                   fit_params=True, height_smoothness=0.0):
    """Refine every texel's parameters jointly against the file's coefficients (module docstring).

    Parameters
    ----------
    btf : pilefit.btf.BTF     DFMF, linear colour model.
    height : (H, W) float     the pile's height (texels), e.g. ``pilefit register``'s map.
    params : dict             a fit's maps: ``basis`` (H, W, 4), ``sigma`` (H, W, 2), ``ks``,
        ``kd`` (H, W, 3), optional term channels (held); the start.
    iterations : int >= 0     Levenberg-Marquardt steps at most (accepted or not; it stops early
        once the damping passes :data:`MAX_DAMPING`).
    lsmr_iterations : int >= 1   LSMR iterations per step.
    damping : float > 0       the starting damping (relative to the column-scaled problem).
    max_jacobian_bytes : int  refuse larger problems (:func:`jacobian_bytes`).
    progress : callable(str) or None   one line per step.
    fit_height : bool         refine the height map too (one more unknown per texel: the hits
        move with it, :meth:`FormationModel.height_slopes`); the blend is re-traced per step.
    height_smoothness : float >= 0   weight of ``0.5 mu sum (h_i - h_j)^2`` over the 4-neighbours
        (periodic), ``mu`` this times the median height column's squared norm at the start: keeps
        the heights that the data barely see (hidden, or behind taller pile) from drifting.
    fit_params : bool         refine the texels' parameters (False with ``fit_height``: the
        height alone, the parameters held; no Jacobian of eq. 5 is built).
    height_bounds : (lo, hi) or None   the heights' bounds (texels); by default the start's
        range widened by 1 texel each way.

    Returns
    -------
    (params, report): the refined maps (the input's shapes; other keys kept) and a dict with
    ``cost`` (the objective before and after each step: ``data_cost``, 0.5 sum of squared
    coefficient residuals, plus the heights' smoothness term),
    ``relative_residual`` (the same as the RMS residual over the file's coefficients' RMS; above
    :data:`MAX_RELATIVE_RESIDUAL` the image formation, i.e. the height map, is not right),
    ``accepted`` (per step), ``seconds`` and, with ``fit_height``, ``height`` (H, W), the
    refined map, and ``height_information`` (H, W), its Jacobian column norms (a confidence).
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
    if height_bounds is None:
        height_bounds = (float(model.height.min()) - 1.0, float(model.height.max()) + 1.0)
    lo_h, hi_h = (float(b) for b in height_bounds)
    if not (np.isfinite(lo_h) and np.isfinite(hi_h) and lo_h < hi_h):
        raise JointError(f"{where}: height_bounds must be finite with lo < hi, got {height_bounds}")
    if fit_height and (model.height.min() < lo_h or model.height.max() > hi_h):
        raise JointError(f"{where}: the start's heights {model.height.min():.3g} .. {model.height.max():.3g} lie "
                         f"outside height_bounds {lo_h:g} .. {hi_h:g}")
    nh = n if fit_height else 0
    ns = n * STATE if fit_params else 0
    if not (nh or ns):
        raise JointError(f"{where}: nothing to refine: fit_params and fit_height are both off")
    t0 = time.perf_counter()
    q = model.per_view(P)
    r = model.residual(q)
    cost = data = 0.5 * float(np.sum(r * r))
    report = {"cost": [cost], "data_cost": [data], "accepted": [], "seconds": 0.0}
    norm = float(np.linalg.norm(model.Z))
    lam = float(damping)
    J = D = A = Dh = None
    mu = None
    H_, W_ = model.shape

    def rough(h):  # the smoothness rows: differences to the right and down neighbours, (2 HW,)
        h = np.reshape(h, (H_, W_))
        return np.concatenate([(np.roll(h, -1, 1) - h).ravel(), (np.roll(h, -1, 0) - h).ravel()])

    def rough_adjoint(g):
        gx, gy = g[:n].reshape(H_, W_), g[n:].reshape(H_, W_)
        return (np.roll(gx, 1, 1) - gx + np.roll(gy, 1, 0) - gy).ravel()

    def smooth_cost(h):
        return 0.5 * mu * float(np.sum(rough(h) ** 2)) if mu else 0.0

    for it in range(int(iterations)):
        if ns and J is None:  # after a rejected step the state, hence the Jacobian and its scales, are the same
            J = _jacobian(model, P, q)
            cw = np.asarray(model._tapsT.multiply(model._tapsT).sum(1)).reshape(n, model.V)  # sum_x w^2 per (s, v)
            # column scales: each parameter's Jacobian norm, the cross terms of a rectified texel's
            # views left out (a scale, not the solution: it only conditions LSMR)
            norms = np.einsum("svkj,sv->sj", np.square(J.reshape(n, model.V, -1, STATE), dtype=np.float64), cw)
            D = np.sqrt(np.maximum(norms, 1e-300))
        if nh and A is None:
            A = model.height_slopes(q)
            Dh = np.maximum(model.height_scales(A), 1e-12)  # guard: a height no view sees moves nothing
            if mu is None:
                mu = float(height_smoothness) * float(np.median(Dh)) ** 2
                cost += smooth_cost(model.height)
                report["cost"][0] = cost
            Dh = np.sqrt(Dh ** 2 + 8.0 * mu)  # the smoothness rows' share of each column's norm

        def mv(x, J=J, D=D, A=A, Dh=Dh):
            out = np.zeros_like(r)
            if ns:
                out += model.blend(np.einsum("spj,sj->sp", J, x[:ns].reshape(n, STATE) / D))
            if nh:
                out += model.height_product(A, x[ns:] / Dh)
            out = out.ravel()
            return np.concatenate([out, np.sqrt(mu) * rough(x[ns:] / Dh)]) if mu else out

        def rmv(y, J=J, D=D, A=A, Dh=Dh):
            ys = y[r.size:]
            y = y[:r.size].reshape(n, -1)
            g = (np.einsum("spj,sp->sj", J, model.blend_adjoint(y)) / D).ravel() if ns else np.zeros(0)
            if not nh:
                return g
            gh = model.height_adjoint(A, y)
            if mu:
                gh = gh + np.sqrt(mu) * rough_adjoint(ys)
            return np.concatenate([g, gh / Dh])

        rhs = r.ravel()
        if nh and mu:
            rhs = np.concatenate([rhs, -np.sqrt(mu) * rough(model.height)])
        op = LinearOperator((rhs.size, ns + nh), matvec=mv, rmatvec=rmv, dtype=np.float64)
        x = lsmr(op, rhs, damp=np.sqrt(lam), maxiter=int(lsmr_iterations))[0]
        Pn = _moved(P, x[:ns].reshape(n, STATE) / D) if ns else P
        before = model.geometry()
        if nh:  # a step past its validity is cut; the heights stay in their bounds
            dh = np.clip(x[ns:] / Dh, -MAX_DH, MAX_DH).reshape(model.shape)
            model.set_height(np.clip(model.height + dh, lo_h, hi_h))
        qn = model.per_view(Pn) if ns else q  # the parameters held: the same per-view coefficients
        rn = model.residual(qn)
        dn = 0.5 * float(np.sum(rn * rn))
        cn = dn + smooth_cost(model.height)
        ok = bool(np.isfinite(cn) and cn < cost)
        if ok:
            P, q, r, cost, data, lam = Pn, qn, rn, cn, dn, max(lam / 3.0, 1e-8)
            J = D = A = Dh = None  # a new state: linearise again
        else:
            model.restore(before)
            lam *= 10.0
        report["cost"].append(cost)
        report["data_cost"].append(data)
        report["accepted"].append(ok)
        if progress is not None:
            progress(f"{'joint' if ns else 'height'} step {it + 1}/{iterations}: cost {cost:.6g} "
                     f"({'accepted' if ok else 'rejected'}), damping {lam:.3g}, {time.perf_counter() - t0:.0f} s")
        if lam > MAX_DAMPING:  # guard: no step this short lowers the cost: a (local) minimum
            if progress is not None:
                progress(f"stopped after step {it + 1}: the damping passed {MAX_DAMPING:g} (a minimum)")
            break
    report["seconds"] = time.perf_counter() - t0
    # relative RMS of the coefficient residual: the judge (MAX_RELATIVE_RESIDUAL); 0 for an empty file
    report["relative_residual"] = [float(np.sqrt(2.0 * c) / norm) if norm > 0 else 0.0 for c in report["data_cost"]]
    if fit_height:
        report["height"] = model.height.copy()
        # how strongly the file's coefficients constrain each height at the end (the column norm
        # of the height's Jacobian, coefficient units per texel of height): a confidence
        report["height_information"] = model.height_scales(model.height_slopes(q)).reshape(model.shape)
    out = dict(params)
    for k in MODEL:
        out[k] = P[k].reshape(np.shape(params[k])).astype(np.asarray(params[k]).dtype)
    return out, report

