"""The encoder: particle frames to a stretch-skinned archive. See :mod:`.api`.

Stages, one module each: :mod:`.outliers`, :mod:`.skeleton`, :mod:`.weights`, :mod:`.transforms`,
:mod:`.stretch`; :mod:`.quantize` (rate control), :mod:`.residual` (the residual layer),
:mod:`.payloads` and :mod:`.writer`; :mod:`.api` runs them. The function
:func:`stretchskin.encode` is the public entry point; this subpackage is named ``encoder`` so
that importing it never hides that function.
"""
