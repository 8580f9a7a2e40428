"""Force kinds: one module each, a validated parameter record and its stage.

``KINDS`` lists every kind as ``(record class, stage class)`` in stage order
(the order of ``plan.stages`` and of the derivative's additions).  See
``forces.base`` for the stage protocol and docs/design.md ("Adding a force kind") for
adding a kind.
"""

from .base import Record, Stage, Stiffness
from .drag import Drag, DragStage
from .fields import FieldsStage, ForceField
from .gravity import Gravity, GravityStage
from .springs import Springs, SpringSet, SpringsStage

__all__ = ["Gravity", "Drag", "Springs", "ForceField", "Record", "Stage", "Stiffness",
           "KINDS", "RECORDS", "bind_stages"]

#: Every force kind, ``(record, stage)``, in stage order.
KINDS = ((Gravity, GravityStage), (Drag, DragStage), (Springs, SpringsStage),
         (ForceField, FieldsStage))
#: The record classes (what ``Scene.add`` accepts as forces).
RECORDS = tuple(r for r, _ in KINDS)


def bind_stages(model):
    """The stages of ``model``'s forces, in stage order; absent kinds (and
    kinds that add nothing, e.g. zero gravity) have none."""
    out = []
    for record, stage in KINDS:
        bound = stage.bind(getattr(model, record.KIND), model)
        if bound is not None:
            out.append(bound)
    return out
