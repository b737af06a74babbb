"""On-disk cache of resistance maps, keyed on everything the map depends on.

A map depends on the geometry, the tissue, the folds, the load G, the contact
model and the grid, and on the code that built it (:data:`MAP_VERSION`).  The
key is a SHA-256 of those; the file is ``<cache dir>/maps/<key>.npz``.  The
cache directory is ``$CAPSULE_ROS_CACHE``, else ``$XDG_CACHE_HOME/capsule_ros``,
else ``~/.cache/capsule_ros``.  A damaged or foreign file is rebuilt, never trusted.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .model.params import CapsuleParams
from .model.resistance import COLUMNS, DEFAULT_STEP, ResistanceMap, build_map

__all__ = ['cache_dir', 'map_key', 'load_or_build', 'MAP_VERSION']

#: bump when the contact model, equilibrium or map layout changes
MAP_VERSION = 1


def cache_dir() -> Path:
    env = os.environ.get('CAPSULE_ROS_CACHE')
    if env:
        return Path(env)
    xdg = os.environ.get('XDG_CACHE_HOME')
    return (Path(xdg) if xdg else Path.home() / '.cache') / 'capsule_ros'


def map_key(params: CapsuleParams, model: str, step: float) -> str:
    """Hex digest of what the map of ``params`` depends on."""
    relevant = {
        'version': MAP_VERSION, 'model': model, 'step': repr(float(step)),
        'R': repr(params.R), 'L': repr(params.L), 'E': repr(params.E), 'H': repr(params.H),
        'G': repr(params.G),
        'folds': [[repr(f.x_b), repr(f.h), repr(f.w)] for f in params.folds],
    }
    return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()[:32]


def _load(path: Path, key: str) -> ResistanceMap | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z['key']) != key:
                return None
            cols = {name: z[name] for name in COLUMNS}
            return ResistanceMap(x0=float(z['x0']), dx=float(z['dx']), residual=z['residual'],
                                 flat=tuple(float(v) for v in z['flat']), model=str(z['model']),
                                 **cols)
    except (OSError, KeyError, ValueError):
        return None


def _store(path: Path, key: str, rmap: ResistanceMap) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix='.npz.tmp')
    try:
        with os.fdopen(fd, 'wb') as fh:
            np.savez(fh, key=key, x0=rmap.x0, dx=rmap.dx, residual=rmap.residual,
                     flat=np.array(rmap.flat), model=rmap.model,
                     **{name: rmap.column(name) for name in COLUMNS})
        os.replace(tmp, path)   # atomic: a concurrent reader sees the old file or the new one
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_or_build(params: CapsuleParams, model: str = 'G', step: float = DEFAULT_STEP,
                  use_cache: bool = True) -> ResistanceMap:
    """The map of ``params`` from the cache, or built (and stored) if absent."""
    key = map_key(params, model, step)
    path = cache_dir() / 'maps' / f'{key}.npz'
    if use_cache and path.is_file():
        cached = _load(path, key)
        if cached is not None:
            return cached
    rmap = build_map(params, model=model, step=step)
    if use_cache:
        try:
            _store(path, key, rmap)
        except OSError:
            pass   # a read-only cache only costs the rebuild next time
    return rmap
