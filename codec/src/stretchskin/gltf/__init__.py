"""glTF 2.0 export: an archive as a skinned, animated .glb that any glTF viewer plays.

    >>> import stretchskin.gltf
    >>> stretchskin.gltf.export_gltf("worm.ssk", "worm.glb", frames="0:100")  # doctest: +SKIP

Modules: :mod:`.mapping` (the bone model as joint nodes, pure numpy), :mod:`.skinweights`
(JOINTS_n / WEIGHTS_n and normals), :mod:`.quantize` (KHR_mesh_quantization, i16 rotations),
:mod:`.draco` (KHR_draco_mesh_compression),
:mod:`.export` (the document, written with pygltflib). Needs the ``gltf`` extra (pygltflib).
See docs/gltf.md for the mapping, why it is exact, and its limits.
"""
from .export import ExportReport, export_gltf, parse_frames

__all__ = ["export_gltf", "ExportReport", "parse_frames"]
