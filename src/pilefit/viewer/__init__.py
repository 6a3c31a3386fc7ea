"""The interactive web viewer (paper section 5): static WebGL2 assets and a local server.

``pilefit view RESULTS_DIR`` serves ``index.html``, ``viewer.js`` and the GLSL sources of this
package on ``127.0.0.1`` together with the eight state textures (see :mod:`.server`).
"""
