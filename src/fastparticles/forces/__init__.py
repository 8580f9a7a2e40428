"""Force kinds: one module each, a validated parameter record and its stage.

``KINDS`` lists every kind as ``(record class, stage class)`` in stage order
(the order of ``plan.stages`` and of the derivative's additions).  See
``forces.base`` for the stage protocol and docs/design.md ("Adding a force kind") for
adding a kind.  A stage may serve several kinds (``PairStage``: Lennard-Jones,
Contact and PairForce share one neighbour list): it is bound once, with the
entries of all of them in ``KINDS`` order.
"""

from .base import Record, Stage, Stiffness
from .drag import Drag, DragStage
from .fields import FieldsStage, ForceField
from .gravity import Gravity, GravityStage
from .pair_records import Contact, LennardJones, PairForce
from .pairs import PairStage
from .springs import Springs, SpringSet, SpringsStage

__all__ = ["Gravity", "Drag", "Springs", "ForceField", "LennardJones", "Contact", "PairForce",
           "Record", "Stage", "Stiffness",
           "KINDS", "RECORDS", "bind_stages"]

#: Every force kind, ``(record, stage)``, in stage order.
KINDS = ((Gravity, GravityStage), (Drag, DragStage), (Springs, SpringsStage),
         (ForceField, FieldsStage), (LennardJones, PairStage), (Contact, PairStage),
         (PairForce, PairStage))
#: The record classes (what ``Scene.add`` accepts as forces).
RECORDS = tuple(r for r, _ in KINDS)


def bind_stages(model):
    """The stages of ``model``'s forces, in stage order; absent kinds (and
    kinds that add nothing, e.g. zero gravity) have none."""
    out = []
    for k, (record, stage) in enumerate(KINDS):
        if any(s is stage for _, s in KINDS[:k]):
            continue  # a shared stage, bound at its first kind
        entries = [e for r, s in KINDS if s is stage for e in getattr(model, r.KIND)]
        bound = stage.bind(entries, model)
        if bound is not None:
            out.append(bound)
    return out
