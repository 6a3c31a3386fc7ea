"""``pilefit post STATE.exr... -o DIR``: post-process fitted textures like the pipeline does.

Each texture's bases are put in the canonical form (the unit axis nearest +z, n up,
sigma.x <= sigma.y), its tangent field oriented consistently and turned toward the state's
brushing direction, and the states aligned with each other (paper section 4.3), with the
library function of the pipeline's postprocess rule (pilefit.post.postprocess_states). The
state of each file comes from --states, else from the file name (<state>.exr). None of these
edits changes the rendered appearance. Writes DIR/<state>.exr and DIR/<state>.json (report): all of
them or, when a write fails, none.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..states import STATES


def register(sub):
    p = sub.add_parser("post", help="post-process fitted textures: canonical bases, orientation, alignment "
                                    "across states", description=__doc__.split("\n\n")[0])
    p.add_argument("textures", nargs="+", help="fitted textures (.exr), one per state")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--states", nargs="+", choices=STATES, default=None,
                   help="the state of each texture, in the same order (default: from the file names)")
    p.add_argument("--method", choices=("tree", "regions", "dominant"), default="tree",
                   help="orientation of the tangent field (default: tree)")
    p.add_argument("--no-preferred-direction", action="store_true",
                   help="do not turn the tangents toward the brushing direction")
    p.add_argument("--no-align-states", action="store_true", help="do not align the states with each other")
    p.set_defaults(func=run)


def _states(paths, given):
    if given is not None:
        if len(given) != len(paths):
            raise ValueError(f"--states names {len(given)} states for {len(paths)} textures")
        names = list(given)
    else:
        names = [Path(p).stem for p in paths]
        bad = [str(p) for p, n in zip(paths, names) if n not in STATES]
        if bad:
            raise ValueError(f"{bad[0]}: the file name is not a state name ({', '.join(STATES)}); "
                             "name the states with --states")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"state {dup[0]} given twice")
    return names


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..atomic import atomic_paths, final_names, temporary_name
    from ._guards import check_outputs, check_writable, refuse_overwrite
    from ..post import postprocess_states
    from ..states import brushing_direction
    from ..textures import TextureError, read_texture, write_texture

    paths = [Path(p) for p in args.textures]
    names = _states(paths, args.states)
    out_dir = Path(args.output)
    targets = [out_dir / f"{n}.exr" for n in names]
    reports_at = [out_dir / f"{n}.json" for n in names]
    check_writable(out_dir, folder=True)
    for dst in targets:
        refuse_overwrite(dst, paths)
    check_outputs(out_dir, targets + reports_at, paths)  # the reports too, and no device or FIFO
    params, attrs = {}, {}
    for name, path in zip(names, paths):
        tex = read_texture(path)
        attrs[name] = tex.pop("_attributes", {})
        params[name] = tex
    shapes = {p["kd"].shape[:2] for p in params.values()}  # the values are checked once, by postprocess_states
    if len(shapes) != 1:
        raise ValueError("textures have different sizes: "
                         + ", ".join(f"{p} {params[n]['kd'].shape[:2]}" for n, p in zip(names, paths)))
    options = {"method": args.method, "preferred_direction": not args.no_preferred_direction,
               "align_states": not args.no_align_states}
    done, reports = postprocess_states(params, {n: brushing_direction(n) for n in names}, options,
                                       where={n: str(p) for n, p in zip(names, paths)}, unit_basis="valid")
    outputs = targets + reports_at
    try:
        with atomic_paths(outputs) as tmps:  # every file or none
            for name, path, tmp, tmp_report in zip(names, paths, tmps, tmps[len(names):]):
                a = {k: v for k, v in attrs[name].items() if not k.startswith("pilefit.bases")}
                a.update({"pilefit.post": json.dumps(options, sort_keys=True), "pilefit.state": name,
                          "pilefit.source": str(path)})
                write_texture(tmp, done[name], attributes=a, bases="canonical")
                tmp_report.write_text(json.dumps(reports[name], indent=1, default=float))
    except (OSError, TextureError) as exc:
        reason = final_names(exc, map(temporary_name, outputs), outputs)
        raise TextureError(f"{out_dir}: cannot write the post-processed textures ({reason}); none of "
                           f"the {len(outputs)} files was kept") from None
    for name, dst in zip(names, targets):
        r = reports[name]
        print(f"{dst}: {100 * r['before']['disagree_share']:.2f}% -> {100 * r['after']['disagree_share']:.2f}% "
              f"of neighbour tangent pairs disagree")
    return 0
