"""One scene, every renderer: the same texture, directional light and orthographic view rendered
by pilefit, Mitsuba 3, pilefit's evaluation of the exported glTF material, three.js, Blender
Cycles and the Khronos glTF Sample Viewer, and the image metrics that compare them.

* :mod:`.scene`: the scene (light, view, plane) and the test textures (a synthetic bump with a
  known anisotropy direction, a crop of a real fit);
* :mod:`.metrics`: log-brightness correlation, highlight orientation, relative RMSE;
* :mod:`.exact`: the exact renderers and the glTF evaluation (in process);
* :mod:`.external`: three.js, the Sample Viewer (headless Chromium) and Blender (subprocess);
* :mod:`.figure`: the side-by-side figure.

``benchmarks/cross_renderer.py`` runs it; ``docs/gltf.md`` has the results.
"""
