"""The lowest layer of hierbal, imported by every other one and by the generator.

- :mod:`.contract`: the one declaration of the generated library's contract (dimensions, buffer
  layouts, status codes, the hierarchy table, parameter ranges), emitted into the generated C
  headers and ``manifest.json`` and read by the Python runtime;
- :mod:`.errors`: :class:`HierbalError`, the root of hierbal's exceptions, and
  :class:`BuildError`;
- :mod:`.stamp`: the build stamp and the bounded JSON reader shared by the build and the runtime;
- :mod:`.files`: atomic writes and the folder locks shared by codegen and the loader;
- :mod:`.paths`: where hierbal's own resources (models, C sources, generated code) live.

It imports nothing else of hierbal and none of the numerics.
"""
