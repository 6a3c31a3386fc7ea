"""Post-processing pipeline: one state, the alignment across states, the entry point (section 4.3).

:func:`postprocess_state` chains the canonical form (:mod:`pilefit.post.canonical`), the
orientation of the tangent field (:mod:`pilefit.post.orientation`) and the quaternion signs;
:func:`align_states` aligns the states with each other; :func:`postprocess_states` is the one
entry point of the pipeline and the CLI, which validates each state once.
"""

from __future__ import annotations

import numpy as np

from pilefit.model import align_quaternion, normalize, quat_multiply
from pilefit.states import STATES

from .canonical import TURN_N, _apply, _arrays, _carry_stderr, _normal_up, _out, _relabel_k, _sort
from .orientation import (align_direction, dominant_direction, label_regions, orient_dominant, orient_regions,
                          orient_spanning_tree, tangent_disagreement, tangent_smoothness, tangents)

__all__ = ["mean_quaternion", "align_signs", "postprocess_state", "align_states", "state_alignment",
           "postprocess_states", "POST_DEFAULTS"]


def mean_quaternion(q, weights=None):
    """Sign-invariant mean rotation: the principal eigenvector of ``sum w q q^T``, shape (4,).

    ``q`` (..., 4). This is the chordal L2 mean of the rotations; it does not depend on the
    signs of the inputs.
    """
    qq = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    w = np.ones(len(qq)) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    M = (qq * w[:, None]).T @ qq
    return np.linalg.eigh(M)[1][:, -1]


def align_signs(q, ref):
    """``q -> -q`` where ``q . ref < 0``; ``ref`` is (4,) or the same shape as ``q``."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)


def _valid_mask(params, shape, where="params"):
    """Texels whose parameters take part in the orientation (``valid`` != 0 if present)."""
    v = params.get("valid")
    if v is None:
        return np.ones(shape, dtype=bool)
    v = np.asarray(v)
    if v.shape != shape:
        raise ValueError(f"{where}: 'valid' must have shape {shape}, got {v.shape}")
    return v != 0


_METHODS = ("tree", "regions", "dominant")


def _check_method(method):
    if method not in _METHODS:
        raise ValueError(f"unknown orientation method {method!r}; expected 'tree', 'regions' or 'dominant'")


# --------------------------------------------------------------------------- pipeline


def postprocess_state(params, preferred_direction=None, method="tree"):
    """Post-process the fitted bases of one brushing state (paper section 4.3, SPEC 5).

    Steps: the unit axis nearest ``+z`` (:func:`relabel_unit_axis`), ``n`` up, :func:`sort_basis`, orientation of the tangent field (``method``), optional
    turn of the whole field toward ``preferred_direction``, quaternion signs toward the mean
    rotation. Only symmetries of ``S`` are applied: ``sigma`` changes only by the exchange of
    the sort, ``kd``/``ks``/everything else is passed through.

    Parameters
    ----------
    params : dict with ``basis`` (H, W, 4), ``sigma`` (H, W, 2), optionally ``valid`` (H, W)
        (invalid texels do not take part in finding the regions or the dominant direction;
        they are oriented like their neighbours).
    preferred_direction : array_like (2,), optional
        2D direction ``(x, y)`` in the texture frame (x right, y up) toward which the dominant
        tangent is turned, e.g. ``pilefit.states.brushing_direction(state)``.
    method : {"tree", "regions", "dominant"}
        How the tangent field is oriented (all three use the same dominant direction ``d`` of
        the largest region for the global sign):

        * ``"tree"`` (default): :func:`orient_spanning_tree`, signs propagated along the
          maximum-agreement spanning tree of the grid;
        * ``"regions"``: the paper's method, :func:`orient_regions`;
        * ``"dominant"``: every tangent toward ``d``, :func:`orient_dominant`.

        Measured on 64x64 synthetic fields with injected flips (6 discs + 5% single texels),
        30% swaps, 20% flipped normals, 0-20 degrees of per-texel angle noise, the field turning
        by +-25 or +-60 degrees (18 cases): ``"tree"`` recovered the true orientation at 100% of
        the texels in all 18 and left exactly the truth's own share of disagreeing pairs;
        ``"regions"`` and ``"dominant"`` fell to 88-99% where the field turns by more than 90
        degrees from ``d`` (a region's or texel's dot with ``d`` is then the wrong test), up to
        3% / 12% disagreeing pairs. On the real Alcantara fits ``"tree"`` leaves the fewest
        disagreeing pairs (top_left with injected flips: 2.8% against 3.7% / 3.1%; the file as
        published has 4.3%) and gives the same result with and without injected flips, since it
        only looks at the axes. ``benchmarks/bench_post.py`` prints these figures.

    Returns
    -------
    params : dict, the post-processed parameters (same dtypes).
    report : dict with ``before`` / ``after`` (:func:`tangent_smoothness`), ``method``,
        ``relabelled``, ``normals_flipped``, ``swapped``, ``flipped`` (shares of texels), ``regions`` (count),
        ``dominant`` (3-vector, after orientation), ``preferred`` (2-vector or None);
        :func:`postprocess_states` adds ``turned_by_alignment``, ``dominant_final`` and
        ``preferred_kept`` (the field as written, after the alignment across states).
    """
    _check_method(method)
    q, s = _arrays(params)
    return _postprocess(params, q, s, preferred_direction, method)


def _postprocess(params, q, s, preferred_direction, method, where="params"):
    """:func:`postprocess_state` on the checked float64 arrays ``q`` (H, W, 4), ``s`` (H, W, 2) of ``params``."""
    valid = _valid_mask(params, q.shape[:2], where)
    before = tangent_smoothness(q, valid)

    s0 = s
    q, s, k = _relabel_k(q, s)
    relabelled = k > 0
    q, down = _normal_up(q)
    q, s, swap = _sort(q, s)

    t = tangents(q)
    marks = tangent_disagreement(q, valid)["texels"] | ~valid
    labels, count = label_regions(marks)
    d = dominant_direction(t, labels)
    if method == "regions":
        sign = orient_regions(t, marks, labels, d)
    elif method == "tree":
        sign = orient_spanning_tree(t, valid)
        # one global sign: the tree's orientation of the largest region toward d
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        big = (labels == np.argmax(sizes)) if count else np.ones_like(valid)
        sign = sign * (1.0 if np.sum((t[big] @ d) * sign[big]) >= 0 else -1.0)
    else:
        sign = orient_dominant(t, d)
    if preferred_direction is not None:
        g = align_direction(d, preferred_direction)
        sign = sign * g
        d = d * g
    flip = sign < 0
    q = _apply(q, TURN_N, flip)
    q = align_signs(q, mean_quaternion(q[valid] if valid.any() else q))

    out = _out(params, q, s, _carry_stderr(params, s0, k, swap))  # the errors follow their axes
    report = {
        "method": method,
        "before": before,
        "after": tangent_smoothness(out["basis"], valid),
        "relabelled": float(relabelled.mean()),
        "normals_flipped": float(down.mean()),
        "swapped": float(swap.mean()),
        "flipped": float(flip.mean()),
        "regions": count,
        "dominant": [float(x) for x in d],
        "preferred": None if preferred_direction is None
        else [float(x) for x in np.asarray(preferred_direction, dtype=np.float64).ravel()],
    }
    return out, report


def _ordered(params_by_state, order, bases=None):
    """The state names of ``params_by_state`` along ``order`` and their bases (H, W, 4) float64.

    Each state is checked (:func:`~pilefit.post.canonical._arrays`) unless its bases are given
    in ``bases`` (already checked); all must have one shape.
    """
    unknown = [k for k in params_by_state if k not in order]
    if unknown:
        raise ValueError(f"states {unknown} are not in the order {tuple(order)}")
    names = [k for k in order if k in params_by_state]
    if not names:
        raise ValueError("align_states: no states given")
    shape, qs = None, {}
    for k in names:
        q = bases[k] if bases is not None else _arrays(params_by_state[k], where=f"state {k!r}")[0]
        if shape is None:
            shape = q.shape
        elif q.shape != shape:
            raise ValueError(f"state {k!r}: basis shape {q.shape} differs from {shape} of {names[0]!r}")
        qs[k] = q
    return names, qs


def align_states(params_by_state, order=STATES):
    """Align the bases of the brushing states with each other (paper section 4.3, SPEC 5-6).

    Along ``order`` (states missing from the dict are skipped), each state's whole tangent
    field is turned 180 degrees about ``n`` when its tangents disagree with those of the
    previous state (sign of the summed per-texel dot), so the spatial consistency inside a
    state is kept; then each texel's quaternion sign is chosen so that its dot with the same
    texel of the previous state is ``>= 0`` (the first state's signs follow its mean rotation).
    Slerp / linear blending between neighbouring states then takes the short way. ``S`` is
    never changed (no sort, no per-texel turn here: run :func:`postprocess_state` first).

    Note: when a texel's tangent turns once around the circle over the eight states, the
    pair last -> first of the cycle necessarily has a negative quaternion dot (a full turn
    is ``q -> -q``); :func:`pilefit.model.slerp` handles that pair by its own sign test.
    :func:`state_alignment` reports it.

    Parameters
    ----------
    params_by_state : dict state -> params (``basis`` (H, W, 4), ``sigma`` (H, W, 2), ...)
    order : sequence of state names, default :data:`pilefit.states.STATES`

    Returns
    -------
    dict state -> params (new dicts, same dtypes), in ``order``.
    """
    names, qs = _ordered(params_by_state, order)
    return _align(params_by_state, names, qs)[0]


def _align(params_by_state, names, qs):
    """:func:`align_states` on the checked bases ``qs`` (state -> (H, W, 4) float64) of ``names``;
    returns ``(params by state, the states whose field was turned by 180 degrees)``."""
    out, turned = {}, set()
    prev_q = prev_t = None
    for k in names:
        p = params_by_state[k]
        q = qs[k]
        t = tangents(q)
        if prev_q is None:
            q = align_signs(q, mean_quaternion(q))
        else:
            if np.sum(t * prev_t) < 0:
                q = quat_multiply(q, TURN_N)
                t = -t
                turned.add(k)
            q = align_signs(q, prev_q)
        out[k] = _out(p, q)
        prev_q, prev_t = q, t
    return out, turned


def state_alignment(params_by_state, order=STATES):
    """How well neighbouring states are aligned, for the report.

    Returns a dict with, for each consecutive pair ``"a->b"`` along ``order`` and for the
    closing pair of the cycle: ``tangent_disagree_share`` (texels whose tangents have a
    negative dot), ``quat_negative_share`` (texels whose quaternions have a negative dot),
    ``nearest_variant_share`` (texels where the stored ``b`` is, up to sign, the symmetry
    variant nearest to ``a`` that :func:`pilefit.model.align_quaternion` -- and so
    :func:`pilefit.model.interpolate_params` -- picks), ``mean_angle_deg`` (mean rotation angle
    between the two stored bases, degrees).
    """
    names, _ = _ordered(params_by_state, order)
    res = {}
    pairs = list(zip(names[:-1], names[1:]))
    if len(names) > 2:
        pairs.append((names[-1], names[0]))
    for a, b in pairs:
        qa = np.asarray(params_by_state[a]["basis"], dtype=np.float64)
        qb = np.asarray(params_by_state[b]["basis"], dtype=np.float64)
        qa, qb = normalize(qa), normalize(qb)
        dq = np.sum(qa * qb, axis=-1)
        dt = np.sum(tangents(qa) * tangents(qb), axis=-1)
        near = np.abs(np.sum(align_quaternion(qb, qa) * qb, axis=-1)) > 1 - 1e-9
        res[f"{a}->{b}"] = {
            "tangent_disagree_share": float(np.mean(dt < 0)),
            "quat_negative_share": float(np.mean(dq < 0)),
            "nearest_variant_share": float(np.mean(near)),
            "mean_angle_deg": float(np.degrees(np.mean(2 * np.arccos(np.clip(np.abs(dq), 0, 1))))),
        }
    return res


#: Options of :func:`postprocess_states` (the pipeline's ``post:`` config section).
POST_DEFAULTS = {"method": "tree", "preferred_direction": True, "align_states": True}


def postprocess_states(params_by_state, directions=None, options=None, order=STATES, where=None,
                       unit_basis=False):
    """Section 4.3 for a set of states: :func:`postprocess_state` each, then :func:`align_states`.

    The one entry point of the pipeline's ``postprocess`` rule and of ``pilefit post`` /
    ``pilefit fit``, so every texture pilefit writes has the same canonical form.

    Parameters
    ----------
    params_by_state : dict state name -> params (``basis`` (H, W, 4), ``sigma`` (H, W, 2), ...)
    directions : dict state name -> 2D brushing direction ``(x, y)`` (texture frame), optional;
        used when ``options["preferred_direction"]`` is true (a state without one keeps the
        orientation of its largest region).
    options : dict, optional
        ``method`` ({"tree", "regions", "dominant"}), ``preferred_direction`` (bool),
        ``align_states`` (bool); defaults :data:`POST_DEFAULTS`.
    order : sequence of state names for the alignment across states. States not in ``order``
        are post-processed but not aligned.
    where : dict state name -> str, optional
        Named in the errors of that state (its file); default ``state '<name>'``.
    unit_basis : bool or "valid"
        Also refuse non-unit quaternions (``"valid"``: on the valid texels, the texture contract
        of files, ``pilefit post``); default: any non-zero one, as every function of :mod:`pilefit.post`.

    Each state is validated once (:func:`pilefit.params.check_params` on every texel, with
    ``basis`` and ``sigma`` required, on an ``(H, W)`` grid); the steps after it do not check again.

    Returns
    -------
    done : dict state -> params; reports : dict state -> report of :func:`postprocess_state`.
    """
    opts = dict(POST_DEFAULTS)
    unknown = set(options or {}) - set(opts)
    if unknown:
        raise ValueError(f"unknown post-processing options {sorted(unknown)}; expected {sorted(opts)}")
    opts.update(options or {})
    directions, where = directions or {}, where or {}
    done, reports = {}, {}
    for state, params in params_by_state.items():
        preferred = directions.get(state) if opts["preferred_direction"] else None
        _check_method(opts["method"])
        name = where.get(state, f"state {state!r}")
        q, s = _arrays(params, where=name, unit_basis=unit_basis)
        done[state], reports[state] = _postprocess(params, q, s, preferred, opts["method"], where=name)
    aligned = [s for s in order if s in done]
    if opts["align_states"] and len(aligned) > 1:
        # the outputs of the symmetries need no new check; their bases as align_states reads them
        bases = {s: np.array(done[s]["basis"], dtype=np.float64) for s in aligned}
        names, qs = _ordered({s: done[s] for s in aligned}, aligned, bases)
        out, turned = _align(done, names, qs)
        done.update(out)
        for s in aligned:  # the report says where the field ended up, not only where step 4 left it
            _after_alignment(reports[s], s in turned)
    return done, reports


def _after_alignment(report, turned):
    """Add to a state's report whether :func:`align_states` turned its field (``turned_by_alignment``),
    the dominant direction of the field as written (``dominant_final``: ``-dominant`` where the
    field was turned) and, with a preferred direction, whether it still points along
    it (``preferred_kept``: the alignment across states wins where the two disagree)."""
    d = np.asarray(report["dominant"], dtype=np.float64)
    d = -d if turned else d  # the turn about each texel's n takes t to -t
    report["turned_by_alignment"] = bool(turned)
    report["dominant_final"] = [float(x) for x in d]
    if report.get("preferred") is not None:
        report["preferred_kept"] = bool(float(d[:2] @ np.asarray(report["preferred"], dtype=np.float64)) >= 0)
