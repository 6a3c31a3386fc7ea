"""Render glTF files in the cross-renderer scene with Blender Cycles, through Blender's glTF importer.

Run with a Python that has the PyPI ``bpy`` package (``make blender-venv``)::

    python render_scene.py JOBS.json

``JOBS.json``: ``{"jobs": [{"glb", "w", "h", "out"}], "light": {"position", "intensity"},
"samples"}`` (written by ``pilefit.crossrender.external.render_blender``). Each job imports the
file into an empty scene, renders it and saves the linear radiance as ``out`` (``.npy``, (h, w, 3)
float32, row 0 at the top). Prints one ``RESULT {json}`` line: Blender's version and the
Principled BSDF inputs the importer drove from the first file.

Conversions from the glTF scene (plane 1 wide in glTF's xy plane, normal +z):
* axes: the importer turns glTF ``(x, y, z)`` into Blender ``(x, -z, y)`` (Y-up to Z-up), so the
  plane faces Blender ``-y`` with texture row 0 toward ``+z``; the light's position is converted
  the same way; the camera sits at ``-y`` looking along ``+y`` with ``+z`` up;
* camera: orthographic, ``ortho_scale`` 1 (the plane's width; Blender fits it to the image's
  larger side), ``w x h`` pixels; pixel filter width 0.01 px (a sample at the pixel centre,
  which is a texel centre, as the other renderers; Cycles' default 1.5 px Blackman-Harris blurs);
* light: a point lamp of radius 0 and power ``4 pi I`` watts for radiant intensity ``I`` W/sr
  (Cycles: a point lamp of power P radiates ``P / (4 pi)`` W/sr, the factor the glTF importer
  uses too); no world light (black, strength 0); direct light only (``max_bounces`` 0);
* colour: view transform Standard, no look, exposure 0, output an OpenEXR (scene-linear,
  float), read back as linear floats; the importer decodes the sRGB colour textures.
"""

import json
import math
import sys

import bpy
import numpy as np


def principled_info():
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    mat = meshes[0].active_material
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")

    def value(name):
        v = bsdf.inputs[name].default_value
        try:
            return [float(x) for x in v]
        except TypeError:
            return float(v)

    names = ("Anisotropic", "Anisotropic Rotation", "Tangent", "Sheen Weight", "Sheen Tint", "Sheen Roughness",
             "Base Color", "Metallic", "Roughness", "Normal")
    info = {n: {"linked": bool(bsdf.inputs[n].is_linked)} for n in names}
    for n in ("Anisotropic", "Sheen Weight", "Metallic", "Roughness"):
        info[n]["value"] = value(n)
    info["distribution"] = bsdf.distribution
    return info


def render(job, light, samples):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=job["glb"])
    info = principled_info()
    scene = bpy.context.scene
    w, h = int(job["w"]), int(job["h"])
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = 1.0 if w >= h else h / w
    cam = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam)
    # a hair off the centre: pixel centres of a square image lie on the quad's diagonal, where
    # Cycles' rays can slip between the two triangles (a dark seam); 1e-5 of the plane moves no texel
    cam.location = (1e-5, -3.0, 1e-5)
    cam.rotation_euler = (math.radians(90.0), 0.0, 0.0)
    scene.camera = cam
    lamp = bpy.data.lights.new("lamp", type="POINT")
    lamp.energy = 4.0 * math.pi * float(light["intensity"])
    lamp.shadow_soft_size = 0.0
    lamp_obj = bpy.data.objects.new("lamp", lamp)
    x, y, z = light["position"]
    lamp_obj.location = (x, -z, y)
    scene.collection.objects.link(lamp_obj)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(samples)
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 0
    scene.cycles.filter_width = 0.01
    scene.cycles.seed = 0
    scene.render.resolution_x = w
    scene.render.resolution_y = h
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    exr = job["out"] + ".exr"
    scene.render.filepath = exr
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(exr)
    px = np.array(img.pixels[:], dtype=np.float32).reshape(h, w, 4)[::-1, :, :3]  # Blender rows: bottom first
    np.save(job["out"], np.ascontiguousarray(px))
    return info


def main(argv):
    spec = json.loads(open(argv[0]).read())
    infos = [render(job, spec["light"], spec["samples"]) for job in spec["jobs"]]
    print("RESULT " + json.dumps({"blender": bpy.app.version_string, "material": infos[0]}))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
