"""``pilefit export TEXTURE.exr --to mitsuba|gltf -o OUT``: take a fitted texture into a renderer.

``--to mitsuba`` writes a ready Mitsuba 3 scene folder (the exact eq. 5 BSDF as the plugin
``pilefit_sggx`` of :mod:`pilefit.mitsuba`, the maps as images Mitsuba reads, a plane and a
sphere, a light, a camera). ``--to gltf`` writes a glTF 2.0 file (``.gltf`` or ``.glb``) whose
standard material (metal-rough + KHR_materials_anisotropy + KHR_materials_sheen + normal map)
is fitted per texel to eq. 5, with the per-texel approximation error as a map
(:mod:`pilefit.gltf`).
"""

from __future__ import annotations

import importlib

from ..scene_defaults import DIRECTIONS, SPHERE_SIZE, format_angles

#: ``--to`` value -> (module, function). Each function takes (texture_path, output, args).
TARGETS = {
    "mitsuba": ("pilefit.mitsuba.export", "export_command"),
    "gltf": ("pilefit.gltf.export", "export_command"),
}


def register(sub):
    p = sub.add_parser("export", help="export an SVBRDF texture to Mitsuba 3 (exact) or glTF 2.0 (approximate)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("texture", help="SVBRDF texture (.exr written by pilefit)")
    p.add_argument("--to", required=True, choices=sorted(TARGETS), help="target renderer / format")
    p.add_argument("-o", "--output", required=True,
                   help="output: a folder for mitsuba, a .gltf or .glb file for gltf")
    scenes = ("plane", "sphere")
    p.add_argument("--light", default=None, metavar="THETA,PHI",
                   help="mitsuba: direction to the light, degrees, of plane.xml (texture frame) and sphere.xml "
                        "(world, z up), as pilefit render --geometry plane|sphere (default: render's, "
                        + ", ".join(f"{g} {format_angles(DIRECTIONS[g][0])}" for g in scenes) + ")")
    p.add_argument("--view", default=None, metavar="THETA,PHI",
                   help="mitsuba: direction to the camera, degrees, as --light (default: render's, "
                        + ", ".join(f"{g} {format_angles(DIRECTIONS[g][1])}" for g in scenes) + ")")
    p.add_argument("--size", type=int, default=None,
                   help=f"mitsuba: image side of sphere.xml in pixels, its resolution parameter (default "
                        f"{SPHERE_SIZE}, as pilefit render --geometry sphere)")
    p.add_argument("--pyramid", choices=("fit", "sggx"), default=None,
                   help="mitsuba: the level-of-detail pyramid sphere.xml's trilinear filter reads: fit "
                        "(default: each level's lobe refitted to its footprint, as pilefit render) or sggx "
                        "(the averaged SGGX matrices, 20-30x faster to build for a large texture)")
    p.add_argument("--anisotropy-convention", default=None, metavar="khr|blender",
                   help="gltf: how the anisotropy is written: khr (default, the KHR_materials_anisotropy text; "
                        "three.js agrees) or blender (the same lobe for Blender's glTF importer, whose "
                        "Principled BSDF maps roughness and strength differently; wrong elsewhere)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args):
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ._guards import check_outputs, check_suffix, check_writable, refuse_overwrite

    folder = args.to == "mitsuba"  # a scene folder, replaced as a whole
    if folder:
        # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
        from ..mitsuba.export import scene_options

        scene_options(args)  # a bad --light / --view / --size before anything is read
        if args.anisotropy_convention is not None:
            raise ValueError("--anisotropy-convention sets how the glTF anisotropy is written: only with --to gltf")
    else:
        given = [o for o in ("light", "view", "size", "pyramid") if getattr(args, o, None) is not None]
        if args.anisotropy_convention is not None:
            # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
            from ..gltf.conventions import check_convention

            check_convention(args.anisotropy_convention)
        if given:
            raise ValueError(f"--{given[0]} sets the Mitsuba scene (camera, light, pyramid): only with --to mitsuba")
    refuse_overwrite(args.output, [args.texture], folder=folder)
    check_writable(args.output, folder=folder, replaced=folder)
    if not folder:  # the extension; the side files (maps, buffer, error map, parameter texture) as -o
        # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
        from ..gltf.export import output_files

        check_suffix(args.output, (".gltf", ".glb"), "a glTF 2.0 file")
        check_outputs(args.output, output_files(args.output)[1:], [args.texture])
    module, func = TARGETS[args.to]
    return getattr(importlib.import_module(module), func)(args.texture, args.output, args)
