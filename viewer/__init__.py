"""Pose-space deformation viewer and rig toolkit.

Layout (the folders are the architecture):

- ``viewer.core``  pure numpy/scipy math: scene model, kinematics, skinning, morphs, animation sampling,
  RBF / Shepard / weighted pose-space interpolation, the solve, the rig, and the numpy twins of the shaders.
  Never imports GL.
- ``viewer.io``    the only code that parses or writes files (glTF container and reader, rig-format parser, rig
  loading, GLB builder, images, atomic writes).
- ``viewer.gpu``   moderngl renderer: receives a context, never opens a window. ``viewer.gpu.context`` is the one
  place that creates GL contexts; ``viewer.gpu.shaders`` the one place that loads shader source.
- ``viewer.authoring``  making a rig: the edits behind ``psd axis``, ``example``, ``mirror``, ``tune`` and the
  viewer's Sculpt section.
- ``viewer.app``   the interactive window; the only package that imports glfw / imgui_bundle.
- ``viewer.commands``  the ``psd`` command, one module per command (the top of the graph: nothing imports it but
  the entry points and the pytest plugin).

docs/architecture.md states the import rules; tests/test_layering.py enforces them.
"""

__version__ = "0.1.0"
