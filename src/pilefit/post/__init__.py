"""Post-processing of fitted SGGX bases within and across brushing states (paper section 4.3, SPEC 5).

A per-texel fit cannot tell apart the bases that give the same SGGX matrix
``S = R diag(sx^2, sy^2, 1) R^T``: the four proper rotations ``R F`` with ``F`` the identity
or a 180-degree turn about ``t``, ``b`` or ``n`` (:func:`pilefit.model.symmetry_variants`),
the 90-degree turn about ``n`` with ``sx`` and ``sy`` exchanged, and ``q ~ -q`` for the
quaternion. Neighbouring texels therefore end up with tangents pointing in opposite
directions, and interpolating such bases (bilinear texture lookup, brushing between states)
sweeps the ellipsoid through wrong orientations. Every edit made here is one of those
symmetries, so ``S`` -- and the rendered appearance -- is unchanged.

Within a state (:func:`postprocess_state`):

0. Canonical unit axis (:func:`relabel_unit_axis`): eq. 5 depends on ``S`` only up to scale,
   so the fit may carry its unit standard deviation on any of the three axes; the basis is
   relabelled cyclically (a proper rotation) so that ``n`` is the axis nearest ``+z``.
1. ``n`` up: a texel whose ``n`` points below the surface is turned 180 degrees about ``t``
   (``b, n -> -b, -n``). ``n ~ -n`` is a symmetry of ``S``; keeping ``n.z >= 0`` makes the
   quaternions of neighbouring texels comparable.
2. :func:`sort_basis`: ``sx <= sy`` by a 90-degree turn about ``n`` (``t, b -> b, -t``).
3. Orientation of the tangent field (``t, b -> -t, -b``, a 180-degree turn about ``n``), by
   one of three methods (``method=``; ``"tree"``, the default, is a spanning-tree propagation,
   :func:`orient_spanning_tree`, which beat the other two in our measurements), or:

   * ``"regions"`` (the paper's): mark texels on a disagreement boundary
     (:func:`tangent_disagreement`), label the unmarked rest (:func:`label_regions`), take the
     mean tangent of the largest region as the dominant direction ``d``, flip every region
     whose summed tangent has a negative dot with ``d``, then give each marked texel the
     orientation of the majority of its already-decided neighbours (grown layer by layer).
   * ``"dominant"``: the same ``d``, then every texel's tangent is turned toward it
     (``t -> -t`` where ``t.d < 0``).

   See :func:`postprocess_state` for which is the default and why.
4. Optionally the whole field is turned so that ``d`` points along a preferred 2D direction
   (the state's brushing direction, :func:`pilefit.states.brushing_direction`, or
   :func:`normal_tilt_direction`).
5. Quaternion signs: ``q -> -q`` where ``q`` has a negative dot with the field's mean rotation,
   so neighbouring quaternions have non-negative dots and linear / bilinear blending of the
   stored components takes the short way.

Across states (:func:`align_states`): each state along ``order`` turns its whole tangent field
(180 degrees about ``n``) to agree with the previous state, and each texel's quaternion sign
is chosen to have a non-negative dot with the same texel in the previous state.

Modules by job: :mod:`~pilefit.post.canonical` (the symmetries, the canonical form),
:mod:`~pilefit.post.orientation` (the tangent field within a state), :mod:`~pilefit.post.states`
(the pipeline of one state, the alignment across states, :func:`postprocess_states`).

All functions are pure: they take params dicts (keys of ``docs/developing.md``) of ``(H, W, ...)``
arrays and return new dicts; arrays not touched are passed through unchanged (not copied).
"""

from .canonical import (CYCLE, QUARTER_N, TURN_N, TURN_T, canonical_form, is_canonical, normal_up,
                        relabel_unit_axis, sort_basis)
from .orientation import (align_direction, dominant_direction, label_regions, normal_tilt_direction,
                          orient_dominant, orient_regions, orient_spanning_tree, tangent_disagreement,
                          tangent_smoothness, tangents)
from .states import (POST_DEFAULTS, align_signs, align_states, mean_quaternion, postprocess_state,
                     postprocess_states, state_alignment)

__all__ = [
    "CYCLE",
    "relabel_unit_axis",
    "canonical_form",
    "TURN_T",
    "TURN_N",
    "QUARTER_N",
    "is_canonical",
    "normal_up",
    "sort_basis",
    "tangents",
    "tangent_disagreement",
    "label_regions",
    "dominant_direction",
    "orient_regions",
    "orient_spanning_tree",
    "orient_dominant",
    "align_direction",
    "normal_tilt_direction",
    "mean_quaternion",
    "align_signs",
    "postprocess_state",
    "align_states",
    "state_alignment",
    "postprocess_states",
    "POST_DEFAULTS",
    "tangent_smoothness",
]
