"""A plan described for one method (``scene.plan(method)``)."""

__all__ = ["PlanView"]


class PlanView:
    """A :class:`Plan` as seen by one method (``scene.plan(method)``): its
    ``str`` and ``stages`` are that method's; everything else is the plan's
    (one Plan, and one set of CSR structures, per scene contents)."""

    def __init__(self, plan, method):
        self.plan = plan
        self.method = method

    @property
    def stages(self):
        return self.plan.stages_for(self.method)

    def __getattr__(self, name):
        return getattr(self.plan, name)

    def __str__(self):
        return self.plan.describe(self.method)

    __repr__ = __str__
