"""The study's conditions by role: the pure speed penalty's dose conditions (``dose_response``) and the constant
of a signal's ``l_risk`` (``matched_constant``, its information-free control)."""

from __future__ import annotations




def matched_constant(conditions, name: str) -> str | None:
    """The ``dose`` condition (an information-free speed penalty) with the same ``l_risk`` as ``name``."""
    by = {c.name: c for c in conditions}
    me = by[name]
    for c in conditions:
        if c.kind == "dose" and c.l_risk == me.l_risk and c.name != name:
            return c.name
    return None


def dose_response(conditions) -> list[str]:
    """The pure speed-penalty conditions in order of dose: the control (``l_risk = 0``), then the ``dose`` conditions by ``l_risk``."""
    zero = [c for c in conditions if c.kind == "control"]
    const = sorted((c for c in conditions if c.kind == "dose"), key=lambda c: c.l_risk)
    return [c.name for c in zero[:1] + const]
