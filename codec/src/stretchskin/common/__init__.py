"""Arithmetic that the encoder and the decoder share, so that both compute it the same way.

- :mod:`.chain`: the chain of bone transforms (spec section 10, steps 1-5);
- :mod:`.predict`: the predictors of the frame stream and zigzag (spec section 9);
- :mod:`.draco`: Draco attribute codes and the position grid (spec sections 5 and 11).

This package imports only :mod:`stretchskin.container.layout`, :mod:`stretchskin.errors` and
:mod:`stretchskin.geometry`; ``decode/`` and ``encoder/`` both import it (docs/architecture.md).
"""
