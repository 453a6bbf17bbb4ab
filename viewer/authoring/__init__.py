"""Making a rig: the edits behind ``psd joints``, ``axis``, ``example``, ``mirror`` and ``tune``, and behind the
viewer's Sculpt section (``viewer.app.sculpting``), which calls these same functions.

Every edit loads the file losslessly (``viewer.io.gltf_document``), changes what it must — ``extras.psd``, the
deformed mesh's morph targets on every primitive, ``mesh.weights``, ``mesh.extras.targetNames``, node weights and
weight animations that must grow or shrink with them (``document``) — and writes it back atomically, after the
loader (and, for examples, the solve) accepted the result. The math lives in ``viewer.core`` (``inverse_skinning``,
``symmetry``, ``tuning``); the command line (``viewer.commands.authoring``) only parses and prints.
"""
