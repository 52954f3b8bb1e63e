"""The deformable-superquadric shape model (DESIGN.md §2), in numpy and in torch:
``primitive`` (the DSQ and its JSON), ``implicit`` (inside-outside function, radial
distance), ``deformation`` (taper and bend, their inverses), ``surface`` (meshes and
area-uniform samples), ``normals``, ``ops`` (numpy/torch dispatch) and ``union`` (a union's
mesh)."""

from dsq.shape.primitive import DSQ, PARAM_NAMES, primitives_from_json, primitives_to_json

__all__ = ["PARAM_NAMES", "DSQ", "primitives_from_json", "primitives_to_json"]
