"""Size properties read off an array attribute (one definition for every ``n_*`` size).

Models and recordings report their sizes (states, inputs, sensors, samples) as the
length of one axis of an array they hold; :func:`axis_length` writes such a read-only
property once::

    class Recording:
        n_samples = axis_length("y", 0, "Number of samples (rows of ``y``).")
"""

from __future__ import annotations

__all__ = ["axis_length"]


def axis_length(attribute: str, axis: int, doc: str) -> property:
    """A read-only property: ``getattr(self, attribute).shape[axis]`` as ``int``.

    Parameters
    ----------
    attribute : str
        Name of the array attribute of the instance (read at every access, so the
        size follows the array when it is replaced).
    axis : int
        Axis whose length is the size.
    doc : str
        Docstring of the property (what the size counts).
    """

    def length(self) -> int:
        return int(getattr(self, attribute).shape[axis])

    return property(length, doc=doc)
