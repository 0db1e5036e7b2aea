"""The encoder: particle frames to a stretch-skinned archive (issue 3). See :mod:`.api`.

Stages, one module each: :mod:`.skeleton`, :mod:`.weights`, :mod:`.transforms`,
:mod:`.stretch`; :mod:`.api` runs them and hands the motion to the container writer.

Importing this subpackage binds the attribute ``stretchskin.encode`` to it, which would hide
the function :func:`stretchskin.encode`; the module is therefore callable and does the same
thing, so ``stretchskin.encode(positions, faces, ...)`` works either way.
"""
from __future__ import annotations

import sys
import types


class _CallableModule(types.ModuleType):
    def __call__(self, positions, faces, path=None, **options):
        from .api import encode
        return encode(positions, faces, path, **options)


sys.modules[__name__].__class__ = _CallableModule
