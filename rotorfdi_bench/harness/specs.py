"""What to run: detector specs, the detector list of a run and the default factory."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from ..utils.jsonio import canonical_json
from .suites import Suite

__all__ = ["DetectorSpec", "default_detector_factory", "parse_detector_list",
           "with_suite_calibration"]


@dataclass(frozen=True)
class DetectorSpec:
    """What to build: ``get_detector(name, **params)``, shown as ``label``."""

    label: str
    name: str
    params: dict = field(default_factory=dict)

    def __hash__(self) -> int:  # params is a dict
        return hash((self.label, self.name, canonical_json(self.params)))


def default_detector_factory(spec: DetectorSpec):
    """Build a detector with :func:`rotorfdi_bench.detectors.get_detector`."""
    try:
        from ..detectors import get_detector
    except ImportError:  # package namespace not populated: the registry module itself
        from ..detectors.registry import get_detector

    return get_detector(spec.name, **spec.params)


def parse_detector_list(names: str | Iterable[str] | None, extra: Iterable[str] = (),
                        suite: Suite | None = None) -> list[DetectorSpec]:
    """Specs from ``"uio,mmp"`` plus ``module:Class`` strings, with the suite's parameters.

    Without ``names`` the suite's default list is used, unless ``extra`` detectors are
    given (then only those). Duplicates are dropped (first occurrence kept); an empty
    list is an error.
    """
    extra = list(extra)
    if names is None:
        items: list[str] = list(suite.detectors) if suite is not None and not extra else []
    elif isinstance(names, str):
        items = [n.strip() for n in names.split(",")]
    else:
        items = [str(n).strip() for n in names]
    items += [str(e).strip() for e in extra]
    seen, specs = set(), []
    for item in items:
        if not item or item in seen:
            continue
        seen.add(item)
        params = suite.params_for(item) if suite is not None else {}
        specs.append(DetectorSpec(label=item, name=item, params=params))
    if not specs:
        raise ValueError("detectors: give at least one detector (e.g. --detectors uio,mmp)")
    return specs


def with_suite_calibration(spec: DetectorSpec, det, suite: Suite,
                           factory: Callable) -> tuple[DetectorSpec, object]:
    """Give the suite's calibration count and seed to detectors that take them.

    A detector whose ``get_params()`` has ``n_calibration`` / ``calibration_seed``
    (every built-in) gets ``suite.n_calibration_episodes`` / ``suite.calibration_seed``
    unless the suite's ``[detectors.<name>]`` table or the caller set them.

    Returns
    -------
    spec, detector
        The (possibly extended) spec and a detector built from it.
    """
    try:
        params = det.get_params()
    except Exception:
        return spec, det
    inject = {}
    if ("n_calibration" in params and "n_calibration" not in spec.params
            and suite.n_calibration_episodes > 0):
        inject["n_calibration"] = suite.n_calibration_episodes
    if "calibration_seed" in params and "calibration_seed" not in spec.params:
        inject["calibration_seed"] = suite.calibration_seed
    if not inject:
        return spec, det
    spec = DetectorSpec(spec.label, spec.name, {**spec.params, **inject})
    return spec, factory(spec)
