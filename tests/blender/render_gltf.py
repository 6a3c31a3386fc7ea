"""Import a glTF file with Blender's own importer and render it headless with Cycles on the CPU.

Run with a Python that has the PyPI ``bpy`` package (``pip install 'pilefit[blender]'``)::

    python render_gltf.py IN.gltf|IN.glb OUT.png [--size 64] [--samples 8]

Prints one JSON line: the imported material's Principled BSDF inputs that the glTF extensions
set (anisotropic, sheen weight, ...), which of them are driven by image textures, and the mean
and maximum of the rendered pixels.
"""

import argparse
import json
import math
import sys

import bpy


def main(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("gltf")
    ap.add_argument("png")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--samples", type=int, default=8)
    a = ap.parse_args(argv)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=a.gltf)
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    if not meshes:
        raise SystemExit("no mesh imported")
    mat = meshes[0].active_material
    nodes = mat.node_tree.nodes
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")

    def linked(name):
        s = bsdf.inputs[name]
        return bool(s.is_linked)

    def value(name):
        v = bsdf.inputs[name].default_value
        try:
            return [float(x) for x in v]
        except TypeError:
            return float(v)

    info = {
        "material": mat.name,
        "anisotropic_linked": linked("Anisotropic"),
        "anisotropic_rotation_linked": linked("Anisotropic Rotation"),
        "anisotropic": value("Anisotropic"),
        "sheen_weight": value("Sheen Weight"),
        "sheen_tint_linked": linked("Sheen Tint"),
        "sheen_roughness_linked": linked("Sheen Roughness"),
        "base_color_linked": linked("Base Color"),
        "normal_linked": linked("Normal"),
        "images": sorted(n.image.name for n in nodes if n.type == "TEX_IMAGE" and n.image),
    }

    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 1.1
    cam = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam)
    # the plane faces glTF +z, which the importer turns into Blender -y: look at it from there
    cam.location = (0.0, -3.0, 0.0)
    cam.rotation_euler = (math.radians(90.0), 0.0, 0.0)
    scene.camera = cam
    sun_data = bpy.data.lights.new("sun", type="SUN")
    sun_data.energy = 3.0
    sun = bpy.data.objects.new("sun", sun_data)
    sun.rotation_euler = (math.radians(60.0), 0.0, math.radians(20.0))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.3
    scene.world = world

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = a.samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x = a.size
    scene.render.resolution_y = a.size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = a.png
    bpy.ops.render.render(write_still=True)

    img = bpy.data.images.load(a.png)
    px = list(img.pixels)
    rgb = [px[i + c] for i in range(0, len(px), 4) for c in range(3)]
    info["pixel_mean"] = sum(rgb) / len(rgb)
    info["pixel_max"] = max(rgb)
    info["nonblack_fraction"] = sum(1 for i in range(0, len(rgb), 3) if max(rgb[i:i + 3]) > 0.02) / (len(rgb) / 3)
    print("RESULT " + json.dumps(info))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
