"""``pilefit brush``: apply a recorded stroke list to the eight state textures.

The stroke file format is documented in :mod:`pilefit.brush`. The output texture holds the
blended ``kd``, ``ks``, ``basis``, ``sigma`` and the final stretch field (channels
``stretch.0``, ``stretch.1``).
"""

from __future__ import annotations


def register(sub):
    p = sub.add_parser("brush", help="apply a recorded stroke list to the eight brushing states",
                       description="Apply a recorded stroke list to the eight state textures. The output "
                                   "texture holds the blended kd, ks, basis, sigma and the final stretch "
                                   "field (channels stretch.0, stretch.1).")
    p.add_argument("states", nargs="+", help="the eight state textures in state order, or a results dir")
    p.add_argument("--strokes", required=True, help="stroke list (JSON, see pilefit.brush)")
    p.add_argument("-o", "--output", required=True, help="output texture (.exr)")
    p.add_argument("--dataset", help="with the pipeline's results folder: which dataset (when it holds several)")
    p.set_defaults(func=run)


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    import numpy as np

    from ..brush import StrokeError, brush_states, initial_stretch, load_states, read_strokes
    from ..params import TERM_KEYS
    from ..post import canonical_form
    from ..textures import write_texture

    from ._guards import MAX_STROKES_BYTES, check_input_size, check_suffix, check_writable, refuse_overwrite

    refuse_overwrite(args.output, [args.strokes, *args.states])
    check_writable(args.output)
    check_suffix(args.output, (".exr",), "an OpenEXR texture")
    check_input_size(args.strokes, MAX_STROKES_BYTES, "--strokes")  # read whole: bounded
    doc = read_strokes(args.strokes)
    states, paths = load_states(args.states, dataset=args.dataset)
    refuse_overwrite(args.output, paths)  # the state files found in a folder
    try:
        params, V = brush_states(states, doc)
    except StrokeError as exc:  # strokes that miss the field or the texture: name the file
        raise StrokeError(f"{args.strokes}: {exc}") from None
    # the blend of canonical states, relabelled per texel where the slerp left another axis
    # nearest +z (S unchanged), so the output has the canonical form of every pilefit texture
    out = canonical_form({k: params[k] for k in ("kd", "ks", "basis", "sigma")})
    out.update({k: params[k] for k in TERM_KEYS if k in params})  # light-transport terms
    out["stretch"] = V
    write_texture(args.output, out, require=(), attributes={"pilefit": "brush", "strokes": args.strokes},
                  bases="canonical")
    V0 = initial_stretch(V.shape[:2], doc["initial_state"])
    moved = int(np.sum(np.any(np.abs(V - V0) > 1e-9, axis=-1)))
    field = doc.get("field")
    where = (f" (from the viewer's {field['size'][0]:g}x{field['size'][1]:g} field, texture repeated "
             f"{field['repeats'][0]:g}x{field['repeats'][1]:g}, wrapped)" if field else "")
    print(f"{len(doc['strokes'])} strokes on {V.shape[1]}x{V.shape[0]} texels{where} ({moved} changed) "
          f"-> {args.output}")
    return 0
