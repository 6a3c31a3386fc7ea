"""The interactive web viewer (paper section 5, figures 7-8): static WebGL2 assets and a local server.

``pilefit view RESULTS_DIR`` serves ``index.html``, ``viewer.js`` and the GLSL sources of this
package on ``127.0.0.1`` together with the eight state textures, the meshes and the sky of
:mod:`.scene` (see :mod:`.server`). The shaders mirror :mod:`pilefit.model` (eq. 5; with the
light-transport terms of :mod:`pilefit.terms`, masking, multiple scattering and the second
specular lobe, where the textures have them),
:func:`pilefit.brush.blend_states` and :func:`pilefit.brush.edit_params`; ``tests/test_viewer_shader.py``
checks them against :mod:`pilefit.render` in headless Chromium.
"""
