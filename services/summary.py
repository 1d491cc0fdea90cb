"""The one-line result of a Generate: how many measurements were given, how closely they were hit.

Pure Python (no ``bpy``), so it is tested without Blender.  ``body`` is a
:class:`bodysize_addon.generate.GeneratedBody` (or anything with its
``targets``, ``measured`` and ``source`` dicts, millimetres; "weight" in kg).
"""

from __future__ import annotations

from ..bodysize_addon.keys import KEYS


def input_error_mm(body) -> float | None:
    """Largest |measured - target| over the given (``source == "input"``) keys, mm; None if none was given."""
    errs = [abs(body.measured[k] - body.targets[k]) for k in KEYS if body.source[k] == "input"]
    return max(errs) if errs else None


def generate_message(name: str, body) -> str:
    """``"Body: 3 given, 23 predicted; inputs hit within 0.4 mm; weighs 61.3 kg"`` (the Generate operator's report).

    The counts are of the 26 measurements; the mass (kg) is added when the body was weighed.
    """
    n_given = sum(body.source[k] == "input" for k in KEYS)
    msg = f"{name}: {n_given} given, {len(KEYS) - n_given} predicted"
    err = input_error_mm(body)
    if err is not None:
        msg += f"; inputs hit within {err:.1f} mm"
    if "weight" in body.measured:
        msg += f"; weighs {body.measured['weight']:.1f} kg"
    return msg
