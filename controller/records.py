"""Frozen slots dataclasses built field by field through their slots: what the hot paths
build every cycle (the AXIS_FB samples, the measurement, the torque command: each a frozen
dataclass whose generated __init__ sets every field with object.__setattr__ by name) in
about half the time.

:func:`builder` gives ``build(*fields)``, the class's own signature (its defaults too),
which leaves the object ``cls(*fields)`` leaves, where the class is a frozen dataclass with
slots, every field an __init__ argument without a default factory, and no __post_init__
(nothing that __init__ does beyond setting the fields); any other class is refused. Pure:
no state, no I/O.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable


def slot_setters(cls: type) -> tuple[Callable[[object, object], None], ...]:
    """The set of each field's slot of `cls`, in field order (TypeError where building
    through them would not be what cls(...) builds)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls.__name__}: not a dataclass")
    fields = dataclasses.fields(cls)
    names = tuple(f.name for f in fields)
    if (hasattr(cls, "__post_init__") or tuple(getattr(cls, "__slots__", ())) != names
            or any(not f.init or f.default_factory is not dataclasses.MISSING
                   for f in fields)):
        raise TypeError(f"{cls.__name__}: not a slots dataclass of plain __init__ fields")
    return tuple(getattr(cls, name).__set__ for name in names)


def builder(cls: type) -> Callable[..., object]:
    """``build(f0, f1, ...)`` with the parameters and defaults of `cls`'s __init__ (see the
    module): object.__new__, then each field through its slot, in field order."""
    setters = slot_setters(cls)
    fields = dataclasses.fields(cls)
    ns: dict[str, object] = {"_new": object.__new__, "_cls": cls}
    params, lines = [], []
    for i, f in enumerate(fields):
        ns[f"_s{i}"] = setters[i]
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            ns[f"_d{i}"] = f.default  # the default object itself
            params.append(f"{f.name}=_d{i}")
        lines.append(f"    _s{i}(obj, {f.name})")
    bound = ", ".join(["_new=_new", "_cls=_cls", *(f"_s{i}=_s{i}" for i in range(len(fields)))])
    # the bound names as positional defaults (read as fast locals; keyword-only ones
    # would cost each call a dict of them)
    source = "\n".join([f"def build({', '.join(params)}, {bound}):",
                        "    obj = _new(_cls)", *lines, "    return obj", ""])
    exec(compile(source, f"<builder of {cls.__name__}>", "exec"), ns)  # noqa: S102
    build = ns["build"]
    build.__qualname__ = build.__name__ = f"build_{cls.__name__}"  # type: ignore[attr-defined]
    build.__doc__ = f"{cls.__name__}(...) built through its slots (controller.records)."
    return build  # type: ignore[return-value]
