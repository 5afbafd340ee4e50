"""Console entry points of the package (``hemidiff-demos``, ``hemidiff-record``, ...)."""
