"""Every format module of the package, imported: named in a pool's forkserver preload.

``batch.worker_modules`` names this module instead of the format modules one by
one, so that the parent can list what its workers import without importing the
``io`` package itself (numpy and pyproj), and start the forkserver first: the
workers' imports then overlap the parent's. A worker's first reader or writer
lookup imports every format module (``io._load_modules``); here the forkserver
has them loaded before it forks.
"""

from . import _MODULES, _load_modules

_load_modules(_MODULES)
