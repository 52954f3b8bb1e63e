"""The deformable-superquadric shape model (DESIGN.md §2), in numpy and in torch."""

from dsq.shape.primitive import DSQ, PARAM_NAMES, primitives_from_json, primitives_to_json

__all__ = ["PARAM_NAMES", "DSQ", "primitives_from_json", "primitives_to_json"]
