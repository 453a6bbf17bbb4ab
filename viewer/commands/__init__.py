"""The ``psd`` commands: one module per command (``info``, ``pose``, ``render``, ``view``, ``check``, ``bench``, and
``authoring/`` with ``joints``, ``axis``, ``example``, ``mirror``, ``tune``), and the pieces they share —
``main`` (the parser, the dispatch, the error exit), ``arguments`` (option groups and value parsing), ``requests``
(what a user asked to see, checked against a rig), ``report`` (warnings), ``framing`` (cameras and panels, no GL),
``pictures`` and ``compose`` (captions, legends, sheets), ``manifest`` and ``imagediff`` (``psd check``).

The top of the import graph: commands may use every layer; nothing imports them but the entry points
(``psd``, ``python -m viewer``) and the pytest plugin.
"""
