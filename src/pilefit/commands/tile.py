"""``pilefit tile STATE.exr... -o DIR --size W H``: larger textures without a visible period.

Each texture is synthesised at W x H texels from randomly offset copies of itself, blended so
that the histograms of its maps are kept (histogram-preserving blending, Heitz and Neyret 2018;
the SGGX lobes mixed as the level-of-detail pyramid mixes them), with the same offsets for every
state, so brushed states stay in register. Writes DIR/<name>.exr for each input: all of them or,
when a write fails, none. View them with pilefit view DIR.
"""

from __future__ import annotations

from pathlib import Path

#: The largest output side, texels (a 8192 x 8192 texture of the layout is about 2 GB of float32).
MAX_SIDE = 8192


def register(sub):
    p = sub.add_parser("tile", help="synthesise larger textures without a visible period (seamless tiling)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("textures", nargs="+", help="fitted textures (.exr), e.g. the states of one sample")
    p.add_argument("-o", "--output", required=True, help="output folder (DIR/<name>.exr per input)")
    p.add_argument("--size", nargs=2, type=int, metavar=("W", "H"), required=True,
                   help="output size, texels (columns, rows)")
    p.add_argument("--seed", type=int, default=0, help="the random offsets (the same for every input; default 0)")
    p.add_argument("--tile", type=float, default=None,
                   help="triangle-grid cell, texels of the input (default a third of its smaller side): larger "
                        "keeps more of the input in one piece, smaller hides its period better")
    p.set_defaults(func=run)


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..atomic import atomic_paths, final_names, temporary_name
    from ._guards import check_memory, check_outputs, check_writable
    from ..textures import TextureError, read_texture, write_texture
    from ..tiling import tile_texture

    W, H = args.size
    if not (1 <= W <= MAX_SIDE and 1 <= H <= MAX_SIDE):
        raise ValueError(f"--size {W} {H}: each side must be 1 to {MAX_SIDE} texels")
    if args.tile is not None and not args.tile >= 2:
        raise ValueError(f"--tile {args.tile}: the grid cell must be at least 2 texels")
    paths = [Path(p) for p in args.textures]
    names = [p.stem for p in paths]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"two inputs named {dup[0]}.exr would write the same output")
    out_dir = Path(args.output)
    targets = [out_dir / f"{n}.exr" for n in names]
    check_writable(out_dir, folder=True)
    check_outputs(out_dir, targets, paths)
    check_memory(W * H * 8 * 64, f"--size {W} {H}")  # the blend's arrays: about 64 float64 per texel
    done = []
    for path in paths:
        tex = read_texture(path)
        attrs = tex.pop("_attributes", {})
        try:
            out = tile_texture(tex, (H, W), seed=args.seed, tile=args.tile)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        invalid = out.pop("_invalid")
        a = {k: v for k, v in attrs.items() if k == "pilefit.state"}
        a.update({"pilefit.source": str(path), "pilefit.tiling": f"seed {args.seed}, tile {args.tile or 'default'}"})
        done.append((out, a, invalid))
    try:
        with atomic_paths(targets) as tmps:  # every file or none
            for tmp, (out, a, _) in zip(tmps, done):
                write_texture(tmp, out, attributes=a, require=("kd", "ks", "basis", "sigma"), bases="canonical")
    except (OSError, TextureError) as exc:
        reason = final_names(exc, map(temporary_name, targets), targets)
        raise TextureError(f"{out_dir}: cannot write the tiled textures ({reason}); none of the "
                           f"{len(targets)} files was kept") from None
    for dst, path, (_, _, invalid) in zip(targets, paths, done):
        note = f", {invalid} invalid texels (every read invalid; the fit's fallback)" if invalid else ""
        print(f"{dst}: {W} x {H} texels from {path}{note}")
    return 0
