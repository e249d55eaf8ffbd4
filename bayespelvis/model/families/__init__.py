"""Structure families: each turns a file's ``[geometry]`` into ``M, K, C``, outputs and input.

A family is a module with four functions:

``parse_geometry(table) -> geometry``
    validate ``[geometry]`` (errors name the dotted field);
``parameters(geometry) -> tuple of str``
    the parameter names the geometry's springs, dashpots and bodies use;
``check_parameters(declared, geometry)``
    that the file declares those names with the right kinds;
``assemble(spec) -> Structure``
    the linear matrices, channels and point map (:class:`~bayespelvis.model.structure.Structure`).

and optionally ``candidates(model) -> list of dict``: the family's own candidate physics for
``diagnose`` (model-file fragments, e.g. the beam's rotary inertia), see
:func:`bayespelvis.diagnose.candidates.library`, and ``structure_mass(model) -> float``: the
structure's mass at the nominal parameters (kg), which scales the prior of the ``sensor_mass``
candidate (:func:`bayespelvis.diagnose.candidates.sensor_mass_upper`); ``GROUNDED_BY_FACTOR = True``
when the family is grounded by ``[model] grounding_factor`` (which must then exceed 1).

The terms and output laws of the file (:mod:`bayespelvis.model.terms`,
:mod:`bayespelvis.model.outputs`) are the same for every family.
"""

from __future__ import annotations

from types import ModuleType

from bayespelvis.errors import ModelError

__all__ = ["FAMILIES", "get_family"]

#: Family name -> module path.
FAMILIES: dict[str, str] = {
    "pelvis": "bayespelvis.model.families.pelvis",
    "beam": "bayespelvis.model.families.beam",
}


def get_family(name: str, path: str = "model.family") -> ModuleType:
    """The family module called ``name``.

    Raises
    ------
    ModelError
        If no family has that name (the message names ``path``).
    """
    if name not in FAMILIES:
        raise ModelError(f"{path}: unknown structure family {name!r}, expected one of {sorted(FAMILIES)}")
    import importlib

    return importlib.import_module(FAMILIES[name])
